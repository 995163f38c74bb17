// CameraImuOptions::held: a given calibration held constant, only the trajectory, biases and
// gravity solved for. The held values come back unchanged, the cost then measures how well the
// data agree with them (the truth fits as well as the free solution, within the noise of the
// freed parameters; a lever arm 5 mm off does not), and Check() refuses what cannot be held.
#include <random>

#include <gtest/gtest.h>

#include "calib/solvers/camera_imu.h"
#include "calib/solvers/camera_imu_test_sim.h"

namespace eurocalib::solvers {
namespace {

using namespace camera_imu_test;

TEST(CameraImuHeld, HeldCalibrationIsKeptAndItsCostMeasuresTheAgreement) {
  std::mt19937 rng(21);
  const double duration = 8.0;
  Truth truth = MakeTruth(duration, 0.004, &rng);
  truth.gyro_matrix << 1.0044, 0.0032, 0.0026, -0.0039, 1.0041, -0.0003, 0.0016, 0.0017, 0.9980;
  truth.accel_matrix << 1.0030, 0.0, 0.0, 0.0020, 0.9975, 0.0, -0.0015, 0.0025, 1.0020;
  const CameraImuInput in = Simulate(truth, duration, &rng);
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = ImuModel::kScaleMisalignment;
  const CameraImuResult free_fit = CalibrateCameraImu(in, opt);
  ASSERT_TRUE(free_fit.trust.usable()) << free_fit.BriefReport();

  // The truth held: every held value comes back bit for bit; the cost is the free fit's plus
  // about half the chi^2 of the 1 + 6 + 15 freed parameters (0.5 * chi^2_22, mean 11).
  CameraImuOptions held = opt;
  held.held.body_from_sensor = {truth.body_from_cam};
  held.held.time_offset_s = {truth.offset};
  held.held.imu_matrices = true;
  held.held.gyro_matrix = truth.gyro_matrix;
  held.held.accel_matrix = truth.accel_matrix;
  const CameraImuResult at_truth = CalibrateCameraImu(in, held);
  const auto& c = at_truth.cameras[0];
  EXPECT_EQ(c.body_from_sensor.translation, truth.body_from_cam.translation);
  EXPECT_LT(RotationDifferenceDeg(c.body_from_sensor, truth.body_from_cam), 1e-9);
  EXPECT_EQ(c.time_offset_s, truth.offset);
  EXPECT_LT((at_truth.gyro_matrix - truth.gyro_matrix).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((at_truth.accel_matrix - truth.accel_matrix).cwiseAbs().maxCoeff(), 1e-15);
  const double excess_truth = at_truth.final_cost - free_fit.final_cost;
  std::cout << "held at the truth: cost " << at_truth.final_cost << ", free " << free_fit.final_cost << "\n";
  EXPECT_GE(excess_truth, -1e-6 * free_fit.final_cost);
  EXPECT_LT(excess_truth, 40.0);  // 0.5 * chi^2_22 beyond its 99.99 % point is ~30

  // A lever arm d = 5 mm off along x, everything else held at the truth, costs 0.5 d^2 I_xx
  // more than the truth, I_xx the conditional information of x, which is at least the marginal
  // 1 / sigma_x^2: so at least 0.5 (d / sigma_x)^2 (a quarter of it allowed for the noise and
  // the variance scales in sigma_x). The scene resolves d: sigma_x below 1.6 mm (over
  // seeds 1-12: 1.17-1.39 mm), d beyond 3 sigma_x.
  const double d = 0.005;
  held.held.body_from_sensor[0].translation += Eigen::Vector3d(d, 0.0, 0.0);
  const CameraImuResult off = CalibrateCameraImu(in, held);
  const double sigma_x = free_fit.cameras[0].translation_std.x();
  const double predicted = 0.5 * (d / sigma_x) * (d / sigma_x);
  std::cout << "lever arm 5 mm off: cost " << off.final_cost << ", predicted excess " << predicted << "\n";
  EXPECT_GT(off.final_cost - at_truth.final_cost, 0.25 * predicted);
  EXPECT_LT(sigma_x, /*max_lever_arm_std_m=*/1.6e-3);
  // The held step points back at the truth: one Gauss-Newton step from a lever arm 5 mm off
  // lands within 3 sigma of where the free fit does (the cost is quadratic over millimetres),
  // and at the truth the step is within the noise.
  const Eigen::Matrix<double, 6, 1>& step = off.cameras[0].held_step;
  const Eigen::Vector3d supported = off.cameras[0].body_from_sensor.translation + step.tail<3>();
  const Eigen::Vector3d fitted = free_fit.cameras[0].body_from_sensor.translation;
  for (int k = 0; k < 3; ++k) {
    EXPECT_LT(std::abs(supported[k] - fitted[k]), 3.0 * free_fit.cameras[0].translation_std[k]) << k;
  }
  EXPECT_GT(-step[3], 0.8 * d);
  EXPECT_LT((c.held_step.tail<3>().array() / free_fit.cameras[0].translation_std.array()).abs().maxCoeff(),
            4.0);
  EXPECT_NE(c.held_time_offset_step_s, 0.0);  // the offset was held too: its step is reported
  EXPECT_LT(std::abs(c.held_time_offset_step_s), 4.0 * free_fit.cameras[0].time_offset_std_s);

  // The calibrated model cannot hold matrices (it holds identity); sizes must match the cameras.
  CameraImuOptions bad = held;
  bad.imu_model = ImuModel::kCalibrated;
  EXPECT_THROW(bad.Check(), std::invalid_argument);
  bad = held;
  bad.held.accel_matrix(0, 1) = 0.001;  // the accelerometer defines B: lower triangular
  EXPECT_THROW(bad.Check(), std::invalid_argument);
  bad = held;
  bad.held.time_offset_s = {0.0, 0.0};
  EXPECT_THROW(CalibrateCameraImu(in, bad), std::invalid_argument);
  bad = held;
  bad.estimate_time_offset = false;
  EXPECT_THROW(bad.Check(), std::invalid_argument);
}

// Nothing held (the default) is the solver as it was: the option is empty.
TEST(CameraImuHeld, DefaultHoldsNothing) {
  const CameraImuOptions opt;
  EXPECT_TRUE(opt.held.empty());
  EXPECT_NO_THROW(opt.Check());
}

}  // namespace
}  // namespace eurocalib::solvers
