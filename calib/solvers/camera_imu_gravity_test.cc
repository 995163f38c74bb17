// Local gravity: simulations whose |g| is 9.81 (near 50 deg latitude) or 9.78 (the equator at
// altitude), solved once told the exact value and once starting from the standard 9.80655. |g|
// is estimated with either IMU model (camera_imu.cc, GravityMagnitudeEstimated), so the two runs
// must agree to a tenth of every std and the estimate must find the simulated value.
#include <random>

#include <gtest/gtest.h>

#include "calib/core/so3.h"
#include "calib/solvers/camera_imu.h"
#include "calib/solvers/camera_imu_test_sim.h"

namespace eurocalib::solvers {
namespace {

using namespace camera_imu_test;

constexpr double kDuration = 8.0;

CameraImuInput SimulateWithGravity(double g, unsigned seed, Truth* truth) {
  std::mt19937 rng(seed);
  *truth = MakeTruth(kDuration, 0.004, &rng);
  truth->gravity_w = Eigen::Vector3d(0.0, -g, 0.0);
  return Simulate(*truth, kDuration, &rng);
}

CameraImuResult Solve(const CameraImuInput& in, ImuModel model, double gravity) {
  CameraImuOptions opt;
  opt.num_threads = 1;
  opt.imu_model = model;
  opt.gravity_magnitude = gravity;
  return CalibrateCameraImu(in, opt);
}

// Each estimate of `a` within `fraction` of its std from `b`'s.
void ExpectSameWithin(const CameraImuResult& a, const CameraImuResult& b, double fraction) {
  const auto& ca = a.cameras[0];
  const auto& cb = b.cameras[0];
  const Eigen::Vector3d dt = ca.body_from_sensor.translation - cb.body_from_sensor.translation;
  const Eigen::Vector3d dr =
      so3::Log<double>(ca.body_from_sensor.rotation * cb.body_from_sensor.rotation.conjugate());
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(std::abs(dt[i]), fraction * ca.translation_std[i]) << "translation axis " << i;
    EXPECT_LT(std::abs(dr[i]), fraction * ca.rotation_std[i]) << "rotation axis " << i;
  }
  EXPECT_LT(std::abs(ca.time_offset_s - cb.time_offset_s), fraction * ca.time_offset_std_s);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      if (a.gyro_matrix_std(i, j) > 0)
        EXPECT_LT(std::abs(a.gyro_matrix(i, j) - b.gyro_matrix(i, j)), fraction * a.gyro_matrix_std(i, j));
    }
  }
}

TEST(CameraImuGravity, CalibratedModelEstimatesLocalGravity) {
  for (const double g : {9.81, 9.78}) {
    Truth truth;
    const CameraImuInput in = SimulateWithGravity(g, 31, &truth);
    const CameraImuResult exact = Solve(in, ImuModel::kCalibrated, g);
    const CameraImuResult standard = Solve(in, ImuModel::kCalibrated, kDefaultGravityMagnitude);
    std::cout << "gravity " << g << ": estimated " << standard.gravity_magnitude << " +- "
              << standard.gravity_magnitude_std << " (white " << standard.gravity_magnitude_std_white
              << "), told the exact value " << exact.gravity_magnitude << "\n"
              << standard.BriefReport();
    ASSERT_TRUE(standard.trust.usable()) << standard.BriefReport();
    ASSERT_TRUE(standard.gravity_magnitude_estimated);
    ASSERT_GT(standard.gravity_magnitude_std, 0.0);
    // The estimate finds the simulated gravity (4 std: a 1 in 15,000 miss) whatever it starts at.
    EXPECT_LT(std::abs(standard.gravity_magnitude - g), 4.0 * standard.gravity_magnitude_std);
    EXPECT_LT(std::abs(standard.gravity_magnitude - exact.gravity_magnitude),
              0.1 * standard.gravity_magnitude_std);
    // The same optimum from both starts: nothing moves by a tenth of its std.
    ExpectSameWithin(standard, exact, 0.1);
    // And the score test does not mistake the gravity error for an accelerometer scale error.
    EXPECT_FALSE(standard.imu_model_misspecified) << standard.imu_model_check;
  }
}

TEST(CameraImuGravity, ScaleMisalignmentEstimatesItToo) {
  const double g = 9.78;  // the larger offset, 0.27 % below standard
  Truth truth;
  const CameraImuInput in = SimulateWithGravity(g, 32, &truth);
  const CameraImuResult exact = Solve(in, ImuModel::kScaleMisalignment, g);
  const CameraImuResult standard = Solve(in, ImuModel::kScaleMisalignment, kDefaultGravityMagnitude);
  std::cout << "scale-misalignment: gravity " << g << " estimated " << standard.gravity_magnitude << " +- "
            << standard.gravity_magnitude_std << " (calibrated model's std on the same motion: "
            << Solve(in, ImuModel::kCalibrated, kDefaultGravityMagnitude).gravity_magnitude_std << ")\n";
  ASSERT_TRUE(standard.trust.usable()) << standard.BriefReport();
  ASSERT_TRUE(standard.gravity_magnitude_estimated);
  EXPECT_LT(std::abs(standard.gravity_magnitude - g), 4.0 * standard.gravity_magnitude_std);
  ExpectSameWithin(standard, exact, 0.1);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j <= i; ++j) {
      EXPECT_LT(std::abs(standard.accel_matrix(i, j) - exact.accel_matrix(i, j)),
                0.1 * standard.accel_matrix_std(i, j))
          << i << j;
    }
  }
  // Held at the wrong value (what the solver did before): the estimates move, by about one std
  // (camera_imu.cc, GravityMagnitudeEstimated); printed, not asserted.
  CameraImuOptions held;
  held.num_threads = 1;
  held.imu_model = ImuModel::kScaleMisalignment;
  held.estimate_gravity_magnitude = false;
  const CameraImuResult wrong = CalibrateCameraImu(in, held);
  EXPECT_EQ(wrong.gravity_magnitude, kDefaultGravityMagnitude);
  EXPECT_FALSE(wrong.gravity_magnitude_estimated);
  const Eigen::Vector3d dr = so3::Log<double>(wrong.cameras[0].body_from_sensor.rotation *
                                              exact.cameras[0].body_from_sensor.rotation.conjugate());
  std::cout << "held at 9.80655: rotation moved by "
            << dr.cwiseQuotient(exact.cameras[0].rotation_std).transpose() << " std\n";
}

}  // namespace
}  // namespace eurocalib::solvers
