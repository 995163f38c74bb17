#include "calib/io/sensor_yaml.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "calib/io/target_yaml.h"
#include "calib/io/test_util.h"

namespace eurocalib::io {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;
using testing::WriteText;

TEST(SensorYaml, ShippedCameraFileParses) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const SensorYaml s = ReadSensorYaml(data + "/euroc/V1_01_easy_excerpt/mav0/cam0/sensor.yaml");
  EXPECT_EQ(s.sensor_type, "camera");
  EXPECT_EQ(s.comment, "VI-Sensor cam0 (MT9M034)");
  ASSERT_TRUE(s.rate_hz);
  EXPECT_EQ(*s.rate_hz, 20.0);
  ASSERT_TRUE(s.resolution);
  EXPECT_EQ((*s.resolution)[0], 752);
  EXPECT_EQ((*s.resolution)[1], 480);
  EXPECT_EQ(s.intrinsics, (std::vector<double>{458.654, 457.296, 367.215, 248.375}));
  EXPECT_EQ(s.distortion_model, "radial-tangential");
  EXPECT_EQ(s.distortion_coefficients,
            (std::vector<double>{-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05}));
  EXPECT_DOUBLE_EQ(s.T_BS(0, 3), -0.0216401454975);
  EXPECT_DOUBLE_EQ(s.T_BS(2, 0), -0.0257744366974);
  EXPECT_TRUE(s.extra.empty());
}

TEST(SensorYaml, ShippedImuFileParses) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const SensorYaml s = ReadSensorYaml(data + "/euroc/cam_april/mav0/imu0/sensor.yaml");
  EXPECT_EQ(s.sensor_type, "imu");
  ASSERT_TRUE(s.imu_noise);
  EXPECT_DOUBLE_EQ(s.imu_noise->gyroscope_noise_density, 1.6968e-04);
  EXPECT_DOUBLE_EQ(s.imu_noise->accelerometer_random_walk, 3.0e-3);
}

TEST(SensorYaml, RoundTripKeepsEveryValueOfEveryShippedFile) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const std::string dir = ScratchDir("yaml_roundtrip");
  int n = 0;
  for (const auto& e : fs::recursive_directory_iterator(data + "/euroc")) {
    if (e.path().filename() != "sensor.yaml") continue;
    const SensorYaml a = ReadSensorYaml(e.path().string());
    const std::string out = dir + "/" + std::to_string(n++) + ".yaml";
    WriteSensorYaml(out, a);
    const SensorYaml b = ReadSensorYaml(out);
    SCOPED_TRACE(e.path().string());
    EXPECT_EQ(a.sensor_type, b.sensor_type);
    EXPECT_EQ(a.comment, b.comment);
    EXPECT_EQ(a.T_BS, b.T_BS);  // bit-exact
    EXPECT_EQ(a.rate_hz, b.rate_hz);
    EXPECT_EQ(a.resolution, b.resolution);
    EXPECT_EQ(a.intrinsics, b.intrinsics);
    EXPECT_EQ(a.distortion_model, b.distortion_model);
    EXPECT_EQ(a.distortion_coefficients, b.distortion_coefficients);
    EXPECT_EQ(a.imu_noise.has_value(), b.imu_noise.has_value());
    if (a.imu_noise) {
      EXPECT_EQ(a.imu_noise->gyroscope_random_walk, b.imu_noise->gyroscope_random_walk);
      EXPECT_EQ(a.imu_noise->accelerometer_noise_density, b.imu_noise->accelerometer_noise_density);
    }
    EXPECT_EQ(a.extra, b.extra);
  }
  EXPECT_GE(n, 10);
  fs::remove_all(dir);
}

TEST(SensorYaml, ToleratesOpenCvDirectiveCrlfAndIndentedKeys) {
  const std::string text =
      "%YAML:1.0\r\n  sensor_type: pose   # a comment\r\n  comment: x\r\n  T_BS:\r\n"
      "    cols: 4\r\n    rows: 4\r\n    data: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.5, 0, 0, 0, 1]\r\n"
      "  my_key: {a: 1}\r\n";
  const SensorYaml s = ParseSensorYaml(text, "mem.yaml");
  EXPECT_EQ(s.sensor_type, "pose");
  EXPECT_EQ(s.T_BS(2, 3), 0.5);
  ASSERT_EQ(s.extra.size(), 1u);
  EXPECT_EQ(s.extra[0].first, "my_key");
}

TEST(SensorYaml, ExtraKeysAndTimeOffsetFollowTheShippedOnes) {
  SensorYaml s;
  s.sensor_type = "camera";
  s.comment = "cam: with colon";
  s.rate_hz = 20;
  s.resolution = std::array<int, 2>{752, 480};
  s.camera_model = "pinhole";
  s.intrinsics = {458.654, 457.296, 367.215, 248.375};
  s.distortion_model = "radial-tangential";
  s.distortion_coefficients = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  s.time_offset_s = 1.25e-3;
  s.extra = {{"time_offset_std_s", "2e-05"}};
  const std::string text = FormatSensorYaml(s);
  EXPECT_LT(text.find("distortion_coefficients"), text.find("time_offset_s"));
  const SensorYaml b = ParseSensorYaml(text, "mem.yaml");
  EXPECT_EQ(b.comment, s.comment);
  EXPECT_EQ(b.time_offset_s, s.time_offset_s);
  EXPECT_EQ(b.extra, s.extra);
  EXPECT_EQ(b.intrinsics, s.intrinsics);
}

TEST(SensorYaml, ErrorsNameTheLineAndWhatWasExpected) {
  try {
    ParseSensorYaml("sensor_type: camera\ncomment: x\nT_BS:\n  cols: 4\n  rows: 3\n  data: [1]\n", "f.yaml");
    FAIL() << "no error";
  } catch (const FormatError& e) {
    EXPECT_EQ(e.path(), "f.yaml");
    EXPECT_EQ(e.line(), 4);
    EXPECT_NE(std::string(e.what()).find("4x4"), std::string::npos) << e.what();
  }
  IssueSink sink;
  ParseSensorYaml("sensor_type: lidar\nrate_hz: abc\n", "g.yaml", &sink);
  ASSERT_GE(sink.issues().size(), 3u);  // unknown type, missing T_BS, bad rate
  EXPECT_EQ(sink.issues()[0].line, 1);
}

TEST(SensorYaml, NonRigidTbsIsRejected) {
  const std::string text =
      "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n"
      "  data: [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n";
  EXPECT_THROW(ParseSensorYaml(text, "f.yaml"), FormatError);
}

TEST(TargetYaml, ShippedAprilGridAndOldCheckerboardKeys) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const TargetConfig t = ReadTargetYaml(data + "/euroc/cam_april/april_6x6.yaml");
  EXPECT_EQ(t.type, TargetConfig::Type::kAprilGrid);
  EXPECT_EQ(t.tag_cols, 6);
  EXPECT_EQ(t.tag_size, 0.088);
  EXPECT_EQ(t.tag_spacing, 0.3);
  EXPECT_EQ(t.NumPoints(), 144);
  // Tag 7 (row 1, col 1): ids b = 1*2*12 + 2 = 26 -> [26, 27, 39, 38].
  EXPECT_EQ(t.TagCornerIds(7), (std::array<int, 4>{26, 27, 39, 38}));
  EXPECT_NEAR(t.Point(27).x(), 0.088 * 1.3 + 0.088, 1e-15);
  EXPECT_NEAR(t.Point(27).y(), 0.088 * 1.3, 1e-15);
  const TargetConfig c = ParseTargetYaml(
      "targetType: 'checkerboard'\ntargetCols: 6\ntargetRows: 7\nrowsMetricSize: 0.06\ncolsMetricSize: "
      "0.05\n",
      "c.yaml");
  EXPECT_EQ(c.NumPoints(), 42);
  EXPECT_EQ(c.Point(7), Eigen::Vector3d(0.05, 0.06, 0));  // r=1, c=1
  const TargetConfig back = ParseTargetYaml(FormatTargetYaml(c), "c2.yaml");
  EXPECT_EQ(back.col_spacing_m, 0.05);
  EXPECT_EQ(back.target_rows, 7);
}

}  // namespace
}  // namespace eurocalib::io
