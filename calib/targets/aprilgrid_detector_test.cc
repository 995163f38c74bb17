#include "calib/targets/aprilgrid_detector.h"

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <set>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/io/target_yaml.h"
#include "calib/targets/image.h"

namespace eurocalib::targets {
namespace {

namespace fs = std::filesystem;

std::string SharedData() {
  const char* p = std::getenv("EUROCALIB_SHARED_DATA");
  return p ? p : "";
}

io::TargetConfig Grid(int cols = 6, int rows = 6) {
  return io::TargetConfig::AprilGrid(cols, rows, 0.088, 0.3);
}

cv::Mat LoadOrSkip(const std::string& path) {
  GreyImage im;
  const LoadResult r = LoadGreyImage(path, &im);
  if (r.status != LoadStatus::kOk) return cv::Mat();
  return cv::Mat(im.height, im.width, CV_8UC1, im.pixels.data()).clone();
}

GreyView ViewOf(const cv::Mat& m) { return {m.data, m.cols, m.rows, static_cast<int>(m.step[0])}; }

// Tag of a corner id of a C-column grid (ids are r * 2C + c on the 2R x 2C lattice).
int TagOfCorner(int id, int tag_cols) {
  const int C = 2 * tag_cols, r = id / C, c = id % C;
  return (r / 2) * tag_cols + c / 2;
}

std::map<int, Eigen::Vector2d> ById(const FrameDetection& d) {
  std::map<int, Eigen::Vector2d> m;
  for (size_t i = 0; i < d.corner_ids.size(); ++i) m[d.corner_ids[i]] = d.corners[i];
  return m;
}

std::vector<std::string> RealFrames() {
  std::vector<std::string> files;
  for (const std::string sub : {"/euroc/cam_april/frames", "/aprilgrid_photos/tumvi"}) {
    const fs::path dir = SharedData() + sub;
    if (!fs::is_directory(dir)) continue;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".png") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  return files;
}

// Every tag on every real frame in ../shared (4 EuRoC frames, 6 16-bit TUM-VI fisheye frames)
// is in view and readable by a person: all 36 tags, all 144 corners.
TEST(AprilGridDetector, AllTagsOnRealFrames) {
  const auto files = RealFrames();
  if (files.empty()) GTEST_SKIP() << "real frames not found under " << SharedData();
  AprilGridDetector det(Grid());
  for (const auto& f : files) {
    const cv::Mat im = LoadOrSkip(f);
    ASSERT_FALSE(im.empty()) << f;
    const FrameDetection d = det.Detect(ViewOf(im));
    EXPECT_EQ(d.status, FrameStatus::kOk) << f << ": " << d.message;
    EXPECT_EQ(d.num_tags, 36) << f;
    EXPECT_EQ(d.corners.size(), 144u) << f;
    EXPECT_TRUE(std::is_sorted(d.corner_ids.begin(), d.corner_ids.end()));
  }
}

// The flat-region threshold that follows the frame's contrast finds what AprilTag's fixed
// default finds, also on dim and unevenly lit copies of the real frames (contrast scaled to 0.12
// about the mean, or brightness falling to 8 % across the frame, then noise of sigma 2 grey
// levels): the same corners, to rounding.
TEST(AprilGridDetector, FlatThresholdFindsWhatAprilTagsDefaultFinds) {
  const auto files = RealFrames();
  if (files.empty()) GTEST_SKIP() << "real frames not found under " << SharedData();
  AprilGridDetector det(Grid());
  AprilGridOptions fixed;
  fixed.flat_contrast_fraction = 0;  // AprilTag's 5 grey levels
  AprilGridDetector det_fixed(Grid(), fixed);
  cv::RNG rng(7);
  constexpr double kSamePositionPx = 1e-6;  // the same refinement from the same tags
  for (const auto& f : files) {
    const cv::Mat im = LoadOrSkip(f);
    ASSERT_FALSE(im.empty()) << f;
    cv::Mat noise(im.size(), CV_64F), dim, shaded;
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 2.0);
    im.convertTo(dim, CV_64F, 0.12, 0.88 * cv::mean(im)[0]);
    im.convertTo(shaded, CV_64F);
    for (int x = 0; x < im.cols; ++x) shaded.col(x) *= 0.08 + 0.92 * x / (im.cols - 1.0);
    cv::Mat dim8, shaded8;
    cv::Mat(dim + noise).convertTo(dim8, CV_8U);  // rounded and saturated
    cv::Mat(shaded + noise).convertTo(shaded8, CV_8U);
    for (const cv::Mat* m : std::initializer_list<const cv::Mat*>{&im, &dim8, &shaded8}) {
      const auto ours = ById(det.Detect(ViewOf(*m))), apriltags = ById(det_fixed.Detect(ViewOf(*m)));
      ASSERT_EQ(ours.size(), apriltags.size()) << f;
      for (const auto& [id, p] : apriltags) {
        ASSERT_TRUE(ours.count(id)) << f << " corner " << id;
        EXPECT_LT((ours.at(id) - p).norm(), kSamePositionPx) << f << " corner " << id;
      }
    }
  }
}

// The corner ids follow Kalibr's layout: checked against the tags' own ids, which come from the
// decoded codes and not from our corner mapping. For every tag, the homography through its four
// corners (board -> image) must place the centres of its neighbouring tags where those tags were
// seen. A mirrored or rotated corner order would put them a tag pitch away.
TEST(AprilGridDetector, CornerIdsFollowKalibrLayout) {
  const std::string path = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_aprilgrid-rs.png";
  if (!fs::exists(path)) GTEST_SKIP() << "missing " << path;
  const io::TargetConfig grid = Grid();
  AprilGridDetector det(grid);
  const FrameDetection d = det.Detect(ViewOf(LoadOrSkip(path)));
  const auto by_id = ById(d);
  auto centre_board = [&](int tag) {
    Eigen::Vector3d s = Eigen::Vector3d::Zero();
    for (int id : grid.TagCornerIds(tag)) s += grid.Point(id);
    return Eigen::Vector2d(s.x() / 4, s.y() / 4);
  };
  auto centre_image = [&](int tag) {
    Eigen::Vector2d s = Eigen::Vector2d::Zero();
    for (int id : grid.TagCornerIds(tag)) s += by_id.at(id);
    return Eigen::Vector2d(s / 4);
  };
  int checked = 0;
  for (int tag = 0; tag < 36; ++tag) {
    std::vector<cv::Point2d> board, image;
    for (int id : grid.TagCornerIds(tag)) {
      board.emplace_back(grid.Point(id).x(), grid.Point(id).y());
      image.emplace_back(by_id.at(id).x(), by_id.at(id).y());
    }
    const cv::Matx33d H(cv::findHomography(board, image, 0));
    const double edge = cv::norm(image[1] - image[0]);
    for (int other : {tag - 1, tag + 1, tag - 6, tag + 6}) {
      if (other < 0 || other >= 36 || (std::abs(other - tag) == 1 && other / 6 != tag / 6)) continue;
      const Eigen::Vector2d b = centre_board(other);
      const cv::Vec3d p = H * cv::Vec3d(b.x(), b.y(), 1);
      const Eigen::Vector2d predicted(p[0] / p[2], p[1] / p[2]);
      EXPECT_LT((predicted - centre_image(other)).norm(), /*max_error_edges=*/0.2 * edge)
          << "tag " << tag << " -> neighbour " << other;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 120);
}

// The full detector (max filter, decimation, prediction pass) finds every corner that plain
// AprilTag on the unfiltered full-resolution frame finds, with the same id, and refines it to
// the same X-junction.
TEST(AprilGridDetector, AgreesWithRawAprilTag) {
  const auto files = RealFrames();
  if (files.empty()) GTEST_SKIP() << "real frames not found under " << SharedData();
  AprilGridOptions raw_options;
  raw_options.max_filter = false;
  raw_options.predict_missing = false;
  raw_options.quad_decimate = 1.0;
  raw_options.max_refine_shift_px = 1e6;  // keep raw-ish corners: compare refined against them
  AprilGridDetector raw(Grid(), raw_options), full(Grid());
  int compared = 0;
  for (const auto& f : files) {
    const cv::Mat im = LoadOrSkip(f);
    const auto a = ById(raw.Detect(ViewOf(im)));
    const auto b = ById(full.Detect(ViewOf(im)));
    for (const auto& [id, p] : a) {
      ASSERT_TRUE(b.count(id)) << f << " corner " << id;
      EXPECT_LT((b.at(id) - p).norm(), 0.05) << f << " corner " << id;  // both refined the same way
      ++compared;
    }
  }
  EXPECT_GT(compared, 100);
}

// Tags cut by the border are dropped; the others keep their corners, and no corner lies within
// the margin.
TEST(AprilGridDetector, DropsTagsAtTheBorder) {
  const std::string path = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_aprilgrid-rs.png";
  if (!fs::exists(path)) GTEST_SKIP() << "missing " << path;
  const cv::Mat full = LoadOrSkip(path);
  const io::TargetConfig grid = Grid();
  AprilGridDetector det(grid);
  const auto whole = ById(det.Detect(ViewOf(full)));
  // Cut the frame through the middle of tag column 2 (lattice columns 4 and 5).
  const int cut_x = static_cast<int>(0.5 * (whole.at(4).x() + whole.at(5).x()));
  const bool keep_right = whole.at(0).x() > cut_x;  // which side holds tag column 0
  const cv::Rect roi =
      keep_right ? cv::Rect(cut_x, 0, full.cols - cut_x, full.rows) : cv::Rect(0, 0, cut_x, full.rows);
  const cv::Mat part = full(roi).clone();
  std::set<int> expected, cut;
  for (int tag = 0; tag < 36; ++tag) {
    int inside = 0;
    for (int id : grid.TagCornerIds(tag)) {
      const double x = whole.at(id).x() - roi.x;
      inside += x >= 4.0 && x <= part.cols - 5.0;
    }
    if (inside == 4)
      expected.insert(tag);
    else if (inside > 0)
      cut.insert(tag);
  }
  ASSERT_EQ(expected.size(), 12u);
  ASSERT_EQ(cut.size(), 6u);
  const FrameDetection d = det.Detect(ViewOf(part));
  ASSERT_EQ(d.status, FrameStatus::kOk) << d.message;
  std::set<int> tags;
  for (size_t i = 0; i < d.corner_ids.size(); ++i) {
    tags.insert(TagOfCorner(d.corner_ids[i], 6));
    EXPECT_GE(d.corners[i].x(), 4.0);
    EXPECT_LE(d.corners[i].x(), part.cols - 5.0);
    EXPECT_LT((d.corners[i] + Eigen::Vector2d(roi.x, 0) - whole.at(d.corner_ids[i])).norm(), 0.01);
  }
  EXPECT_EQ(tags, expected);
}

// A grid of 6 x 3 tags sees the bottom half of the real 6 x 6 board: ids 18..35 are outside it
// and ignored, the others are found with the same corners.
TEST(AprilGridDetector, IgnoresIdsOutsideTheGrid) {
  const std::string path = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_aprilgrid-rs.png";
  if (!fs::exists(path)) GTEST_SKIP() << "missing " << path;
  const cv::Mat im = LoadOrSkip(path);
  AprilGridDetector full(Grid()), half(Grid(6, 3));
  const auto all = ById(full.Detect(ViewOf(im)));
  const FrameDetection d = half.Detect(ViewOf(im));
  ASSERT_EQ(d.status, FrameStatus::kOk) << d.message;
  EXPECT_EQ(d.num_tags, 18);
  EXPECT_GT(d.stats.ids_outside_grid, 0);
  for (size_t i = 0; i < d.corner_ids.size(); ++i) {
    ASSERT_LT(d.corner_ids[i], 6 * 12);                                // 3 tag rows = 6 lattice rows of 12
    EXPECT_LT((d.corners[i] - all.at(d.corner_ids[i])).norm(), 0.01);  // same junction
  }
}

// A copy of tag 14 pasted beside the board: its id is seen twice, so both copies are dropped
// (and it is not predicted either); the other 35 tags are unaffected.
TEST(AprilGridDetector, DuplicatedIdsDropAllCopies) {
  const std::string path = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_aprilgrid-rs.png";
  if (!fs::exists(path)) GTEST_SKIP() << "missing " << path;
  const cv::Mat im = LoadOrSkip(path);
  const io::TargetConfig grid = Grid();
  AprilGridDetector det(grid);
  const auto whole = ById(det.Detect(ViewOf(im)));
  std::vector<cv::Point2f> corners;
  for (int id : grid.TagCornerIds(14)) corners.emplace_back(whole.at(id).x(), whole.at(id).y());
  const cv::Rect box = cv::boundingRect(corners);
  const int pad = cvRound(0.12 * box.width);  // most of the white gap, none of the neighbours
  const cv::Rect src(box.x - pad, box.y - pad, box.width + 2 * pad, box.height + 2 * pad);
  cv::Mat pasted = im.clone();
  im(src).copyTo(pasted(cv::Rect(20, 300, src.width, src.height)));
  const FrameDetection d = det.Detect(ViewOf(pasted));
  ASSERT_EQ(d.status, FrameStatus::kOk) << d.message;
  EXPECT_EQ(d.num_tags, 35);
  EXPECT_EQ(d.stats.duplicate_ids, 2);
  for (int id : d.corner_ids) EXPECT_NE(TagOfCorner(id, 6), 14);
  // Control: with tag 14 painted out of the board, the pasted copy alone is decoded, and the
  // neighbour check rejects it for sitting far from where tags 8..20 put id 14.
  cv::Mat alone = pasted.clone();
  alone(src).setTo(255);
  AprilGridOptions no_prediction;
  no_prediction.predict_missing = false;
  AprilGridDetector det2(grid, no_prediction);
  const FrameDetection c = det2.Detect(ViewOf(alone));
  EXPECT_EQ(c.stats.tags_inconsistent, 1);
  EXPECT_EQ(c.stats.duplicate_ids, 0);
  for (int id : c.corner_ids) EXPECT_NE(TagOfCorner(id, 6), 14);
}

// Too few tags: the frame is reported with its tag count and returns no corners.
TEST(AprilGridDetector, TooFewTagsGivesNoRows) {
  const std::string path = SharedData() + "/euroc/cam_april/frames/cam0_unknown_time_aprilgrid-rs.png";
  if (!fs::exists(path)) GTEST_SKIP() << "missing " << path;
  const cv::Mat full = LoadOrSkip(path);
  const io::TargetConfig grid = Grid();
  AprilGridDetector det(grid);
  const auto whole = ById(det.Detect(ViewOf(full)));
  // Keep only tags 0, 1, 6, 7 (and half the gap around them): paint the rest of the frame white.
  std::vector<cv::Point> hull_in, hull;
  for (int tag : {0, 1, 6, 7})
    for (int id : grid.TagCornerIds(tag))
      hull_in.emplace_back(cvRound(whole.at(id).x()), cvRound(whole.at(id).y()));
  cv::convexHull(hull_in, hull);
  cv::Mat mask(full.size(), CV_8UC1, cv::Scalar(0));
  cv::fillConvexPoly(mask, hull, cv::Scalar(255));
  const int half_gap = cvRound(0.15 * (whole.at(1) - whole.at(0)).norm());
  cv::dilate(mask, mask,
             cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * half_gap + 1, 2 * half_gap + 1)));
  cv::Mat part = full.clone();
  part.setTo(255, mask == 0);
  const FrameDetection d = det.Detect(ViewOf(part));
  EXPECT_EQ(d.status, FrameStatus::kTooFewTags) << d.message;
  EXPECT_EQ(d.num_tags, 4);
  EXPECT_TRUE(d.corners.empty());
  EXPECT_EQ(det.min_tags(), 7);
}

TEST(AprilGridDetector, NothingOnBlankOrNoise) {
  AprilGridDetector det(Grid());
  cv::Mat blank(480, 752, CV_8UC1, cv::Scalar(128));
  EXPECT_EQ(det.Detect(ViewOf(blank)).status, FrameStatus::kNoTarget);
  cv::Mat noise(480, 752, CV_8UC1);
  cv::RNG rng(7);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  const FrameDetection d = det.Detect(ViewOf(noise));
  EXPECT_EQ(d.status, FrameStatus::kNoTarget);
  EXPECT_TRUE(d.corners.empty());
}

TEST(AprilGridDetector, RejectsBadArguments) {
  const io::TargetConfig checker = io::TargetConfig::Checkerboard(6, 7, 0.06, 0.06);
  EXPECT_THROW(AprilGridDetector{checker}, std::invalid_argument);
  AprilGridOptions o;
  o.quad_decimate = 0.5;
  EXPECT_THROW(AprilGridDetector(Grid(), o), std::invalid_argument);
  AprilGridDetector det(Grid());
  EXPECT_THROW(det.Detect(GreyView{}), std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::targets
