// Truncated and garbage files fed to every parser: each must throw FormatError (or parse), never
// crash, hang or throw anything else.
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "calib/io/csv.h"
#include "calib/io/ply.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/target_yaml.h"
#include "calib/io/test_util.h"

namespace eurocalib::io {
namespace {

template <typename F>
void ExpectFormatErrorOrSuccess(F&& parse, const std::string& what) {
  try {
    parse();
  } catch (const FormatError&) {
  } catch (const std::exception& e) {
    ADD_FAILURE() << what << ": threw a non-FormatError: " << e.what();
  }
}

std::string Mutate(const std::string& text, std::mt19937& rng) {
  std::string s = text;
  std::uniform_int_distribution<int> op(0, 3);
  std::uniform_int_distribution<int> byte(0, 255);
  switch (op(rng)) {
    case 0:  // truncate
      s.resize(std::uniform_int_distribution<size_t>(0, s.size())(rng));
      break;
    case 1:  // flip bytes
      for (int k = 0; k < 5 && !s.empty(); ++k) {
        s[std::uniform_int_distribution<size_t>(0, s.size() - 1)(rng)] = static_cast<char>(byte(rng));
      }
      break;
    case 2:  // pure garbage
      s.assign(std::uniform_int_distribution<size_t>(0, 400)(rng), ' ');
      for (char& c : s) c = static_cast<char>(byte(rng));
      break;
    default:  // duplicate a chunk
      if (!s.empty()) {
        const size_t a = std::uniform_int_distribution<size_t>(0, s.size() - 1)(rng);
        s.insert(a, s.substr(a, 40));
      }
  }
  return s;
}

TEST(Fuzz, EveryParserRejectsGarbageCleanly) {
  const std::string dir = testing::ScratchDir("fuzz");
  const std::string path = dir + "/f";
  const std::string sensor =
      "sensor_type: camera\ncomment: c\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n"
      "         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n"
      "rate_hz: 20\nresolution: [752, 480]\nintrinsics: [458.6, 457.2, 367.2, 248.3]\n";
  const std::string imu = Layout(CsvKind::kImu).Header() + "\n1,0.1,0.2,0.3,1,2,9.8\n2,0.1,0.2,0.3,1,2,9.8\n";
  const std::string cam = "#timestamp [ns],filename\n1,1.png\n2,2.png\n";
  const std::string det = "#timestamp [ns],corner_id,u [px],v [px]\n1,0,1.5,2.5\n1,1,3,4\n";
  const std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
      "property float z\nend_header\n1 2 3\n";
  const std::string target =
      "target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\ntagSpacing: 0.3\n";
  std::mt19937 rng(1234);
  for (int i = 0; i < 300; ++i) {
    testing::WriteText(path, Mutate(sensor, rng));
    ExpectFormatErrorOrSuccess([&] { ReadSensorYaml(path); }, "sensor.yaml");
    testing::WriteText(path, Mutate(imu, rng));
    ExpectFormatErrorOrSuccess([&] { ReadTimedTable(path, CsvKind::kImu); }, "imu csv");
    testing::WriteText(path, Mutate(cam, rng));
    ExpectFormatErrorOrSuccess([&] { ReadCameraCsv(path); }, "camera csv");
    testing::WriteText(path, Mutate(det, rng));
    ExpectFormatErrorOrSuccess([&] { ReadDetectionsCsv(path); }, "detections csv");
    testing::WriteText(path, Mutate(ply, rng));
    ExpectFormatErrorOrSuccess([&] { ReadPly(path); }, "ply");
    testing::WriteText(path, Mutate(target, rng));
    ExpectFormatErrorOrSuccess([&] { ReadTargetYaml(path); }, "target yaml");
  }
  EXPECT_THROW(ReadSensorYaml(dir + "/missing.yaml"), FormatError);
  EXPECT_THROW(ReadTimedTable(dir + "/missing.csv", CsvKind::kImu), FormatError);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace eurocalib::io
