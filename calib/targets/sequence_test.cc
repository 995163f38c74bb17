#include "calib/targets/sequence.h"

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

namespace eurocalib::targets {
namespace {

namespace fs = std::filesystem;

std::string SharedData() {
  const char* p = std::getenv("EUROCALIB_SHARED_DATA");
  return p ? p : "";
}

io::TargetConfig Grid() { return io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3); }

// A stream of the real frames (repeated), a missing file and a truncated one: results are in
// input order, bad frames are reported and skipped, and any number of threads gives exactly
// the same rows.
TEST(DetectSequence, SameResultsForAnyJobsAndBadFramesReported) {
  const fs::path frames = SharedData() + "/euroc/cam_april/frames";
  if (!fs::is_directory(frames)) GTEST_SKIP() << "missing " << frames;
  const fs::path tmp = fs::temp_directory_path() / ("eurocalib_seq_test_" + std::to_string(::getpid()));
  fs::create_directories(tmp);
  {
    std::ifstream in(frames / "cam0_1403709395937837056.png", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(tmp / "cut.png", std::ios::binary) << bytes.substr(0, bytes.size() / 3);
  }
  std::vector<std::string> paths;
  std::vector<TimestampNs> t;
  const std::vector<std::string> names{"cam0_1403709395937837056.png", "cam0_unknown_time_aprilgrid-rs.png",
                                       "cam0_unknown_time_yac.png", "cam1_1403709395937837056.png"};
  for (int rep = 0; rep < 3; ++rep)
    for (const auto& n : names) paths.push_back((frames / n).string());
  paths.insert(paths.begin() + 5, (tmp / "missing.png").string());
  paths.insert(paths.begin() + 2, (tmp / "cut.png").string());
  for (size_t i = 0; i < paths.size(); ++i)
    t.push_back(1403709395937837056LL + static_cast<TimestampNs>(i) * 50000000LL);

  SequenceOptions one;
  one.jobs = 1;
  SequenceOptions two;
  two.jobs = 2;
  int calls = 0;
  const SequenceResult a = DetectSequence(paths, t, Grid(), one, [&](int done, int total) {
    EXPECT_EQ(done, ++calls);
    EXPECT_EQ(total, static_cast<int>(paths.size()));
    return true;
  });
  const SequenceResult b = DetectSequence(paths, t, Grid(), two);
  fs::remove_all(tmp);

  ASSERT_EQ(a.frames.size(), paths.size());
  ASSERT_EQ(b.frames.size(), paths.size());
  EXPECT_EQ(b.jobs, 2);
  for (size_t i = 0; i < paths.size(); ++i) {
    EXPECT_EQ(a.frames[i].path, paths[i]);
    EXPECT_EQ(a.frames[i].t_ns, t[i]);
    EXPECT_EQ(a.frames[i].status, b.frames[i].status);
    EXPECT_EQ(a.frames[i].num_corners, b.frames[i].num_corners);
  }
  EXPECT_EQ(a.frames[2].status, FrameStatus::kUnreadable);
  EXPECT_EQ(a.frames[6].status, FrameStatus::kMissing);
  int ok = 0;
  for (const auto& f : a.frames) ok += f.status == FrameStatus::kOk;
  EXPECT_EQ(ok, 12);
  ASSERT_EQ(a.detections.t_ns.size(), 12u * 144u);
  EXPECT_EQ(a.detections.t_ns, b.detections.t_ns);
  EXPECT_EQ(a.detections.corner_id, b.detections.corner_id);
  EXPECT_EQ((a.detections.uv - b.detections.uv).cwiseAbs().maxCoeff(), 0.0);  // bit-identical
  for (size_t i = 1; i < a.detections.t_ns.size(); ++i) {
    const bool ordered = a.detections.t_ns[i - 1] < a.detections.t_ns[i] ||
                         (a.detections.t_ns[i - 1] == a.detections.t_ns[i] &&
                          a.detections.corner_id[i - 1] < a.detections.corner_id[i]);
    ASSERT_TRUE(ordered) << "row " << i;
  }
}

TEST(DetectSequence, CancelStopsEarly) {
  const fs::path f = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_yac.png";
  if (!fs::exists(f)) GTEST_SKIP() << "missing " << f;
  std::vector<std::string> paths(20, f.string());
  std::vector<TimestampNs> t(20);
  for (int i = 0; i < 20; ++i) t[i] = i;
  SequenceOptions o;
  o.jobs = 2;
  const SequenceResult r = DetectSequence(paths, t, Grid(), o, [](int done, int) { return done < 3; });
  EXPECT_TRUE(r.cancelled);
  EXPECT_EQ(r.frames.size(), 3u);
}

TEST(DetectSequence, RejectsMismatchedArguments) {
  EXPECT_THROW(DetectSequence({"a.png"}, {}, Grid(), SequenceOptions()), std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::targets
