#include "calib/synthetic/generator.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "calib/core/constants.h"
#include "calib/io/csv.h"
#include "calib/io/sensor_yaml.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/scene.h"

namespace eurocalib::synthetic {
namespace {

namespace fs = std::filesystem;

fs::path TempDir(const std::string& name) {
  const fs::path p =
      fs::temp_directory_path() / ("eurocalib_synth_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

std::string ReadAll(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// Same seed, different thread counts: byte-identical images and IMU data.
TEST(Generator, DeterministicWhateverTheThreadCount) {
  SynthOptions o;
  o.scenario = "imu_april";
  o.seed = 7;
  o.duration_s = 0.5;
  o.render.supersampling = 2;
  o.output = TempDir("a").string();
  o.num_threads = 1;
  const SynthSummary a = Generate(o);
  SynthOptions o2 = o;
  o2.output = TempDir("b").string();
  o2.num_threads = 3;
  Generate(o2);
  ASSERT_GT(a.frames_per_camera, 5);
  const io::CameraList list = io::ReadCameraCsv((fs::path(o.output) / "mav0/cam1/data.csv").string());
  ASSERT_EQ(static_cast<int>(list.t_ns.size()), a.frames_per_camera);
  for (const auto& name : list.filename) {
    EXPECT_EQ(ReadAll(fs::path(o.output) / "mav0/cam1/data" / name),
              ReadAll(fs::path(o2.output) / "mav0/cam1/data" / name))
        << name;
  }
  EXPECT_EQ(ReadAll(fs::path(o.output) / "mav0/imu0/data.csv"),
            ReadAll(fs::path(o2.output) / "mav0/imu0/data.csv"));
  const cv::Mat img =
      cv::imread((fs::path(o.output) / "mav0/cam0/data" / list.filename[0]).string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(img.cols, 752);
  EXPECT_EQ(img.rows, 480);
  EXPECT_EQ(img.type(), CV_8U);
  fs::remove_all(o.output);
  fs::remove_all(o2.output);
}

// IMU samples minus the true rates and biases are white noise of the stated discrete sigma.
TEST(Generator, ImuNoiseHasTheDiscretisedDensity) {
  SinusoidTrajectory tr;
  tr.position_terms.push_back({Eigen::Vector3d(0.3, -0.2, 0.1), 4.0, 0.3});
  tr.rotation_terms.push_back({Eigen::Vector3d(0.5, 0.2, -0.3), 3.0, 1.0});
  const io::ImuNoise n = kEurocImuNoise;
  const TimestampNs dt_ns = 5000000;
  const int N = 40000;
  ImuSensorModel sensor = ImuSensorModel::FromNoise(n);
  sensor.gyro_bias0 = Eigen::Vector3d(0.01, 0, 0);
  sensor.accel_bias0 = Eigen::Vector3d(0, 0.1, 0);
  const ImuSimulation sim =
      SimulateImu(tr, 0, 0, dt_ns, N, Eigen::Vector3d(0, 0, -kDefaultGravityMagnitude), sensor, 11);
  const double dt = 0.005;
  Eigen::MatrixXd bias(N, 6);
  bias << sim.gyro_bias, sim.accel_bias;
  const Eigen::MatrixXd white = sim.measurements - sim.true_rates - bias;
  for (int c = 0; c < 6; ++c) {
    const double expected =
        (c < 3 ? n.gyroscope_noise_density : n.accelerometer_noise_density) / std::sqrt(dt);
    const double sd = std::sqrt(white.col(c).squaredNorm() / N);
    EXPECT_NEAR(sd / expected, 1.0, /*4 sigma of the estimate=*/4.0 / std::sqrt(2.0 * N)) << "column " << c;
  }
  // Bias increments: random_walk * sqrt(dt) per step.
  for (int c = 0; c < 6; ++c) {
    const Eigen::VectorXd b = bias.col(c);
    const Eigen::VectorXd db = b.tail(N - 1) - b.head(N - 1);
    const double expected = (c < 3 ? n.gyroscope_random_walk : n.accelerometer_random_walk) * std::sqrt(dt);
    EXPECT_NEAR(std::sqrt(db.squaredNorm() / (N - 1)) / expected, 1.0, 4.0 / std::sqrt(2.0 * N));
  }
  // At rest and level the accelerometer reads +g up (specific force), not -g.
  SinusoidTrajectory still;
  const ImuSimulation rest = SimulateImu(
      still, 0, 0, dt_ns, 1, Eigen::Vector3d(0, 0, -kDefaultGravityMagnitude), ImuSensorModel{}, 1);
  EXPECT_NEAR(rest.measurements(0, 5), kDefaultGravityMagnitude, 1e-12);
}

TEST(Generator, TrackerScenarioWritesTruthAndRejectsCameras) {
  SynthOptions o;
  o.scenario = "vicon_room";
  o.duration_s = 3.0;
  o.time_offset_s = -0.3;
  o.output = TempDir("vicon").string();
  const SynthSummary s = Generate(o);
  EXPECT_GT(s.tracker_samples, 250);
  const io::SensorYaml truth =
      io::ReadSensorYaml((fs::path(o.output) / "truth/mav0/vicon0/sensor.yaml").string());
  ASSERT_TRUE(truth.time_offset_s.has_value());
  EXPECT_DOUBLE_EQ(*truth.time_offset_s, -0.3);
  EXPECT_FALSE(fs::exists(fs::path(o.output) / "mav0/cam0"));
  EXPECT_FALSE(fs::exists(fs::path(o.output) / "mav0/vicon0/truth.yaml"));
  // The world's gravity is the solvers' default, and truth.yaml says so.
  const std::string truth_yaml = ReadAll(fs::path(o.output) / "truth/truth.yaml");
  EXPECT_NE(truth_yaml.find("gravity_world: [0.0, 0.0, -9.80655]"), std::string::npos)
      << truth_yaml.substr(0, 600);
  o.num_cameras = 1;
  EXPECT_THROW(Generate(o), std::invalid_argument);
  o.num_cameras = -1;
  o.time_offset_s = 0.7;
  EXPECT_THROW(Generate(o), std::invalid_argument);
  o.scenario = "no_such_scenario";
  EXPECT_THROW(Generate(o), std::invalid_argument);
  fs::remove_all(o.output);
}

}  // namespace
}  // namespace eurocalib::synthetic
