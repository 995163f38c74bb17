#include "calib/imu/imu_residuals.h"

#include <random>

#include <gtest/gtest.h>

#include "calib/imu/imu_noise.h"

namespace eurocalib::imu {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;

// EuRoC's ADIS16448 densities: gyro noise, gyro random walk, accel noise, accel random walk.
io::ImuNoise EurocNoise() { return {1.6968e-4, 1.9393e-5, 2e-3, 3e-3}; }

TEST(ImuNoise, DiscretisesDensities) {
  const DiscreteImuNoise d = Discretise(EurocNoise(), 0.005);
  EXPECT_NEAR(d.gyro_sample_sigma, 1.6968e-4 / std::sqrt(0.005), 1e-15);
  EXPECT_NEAR(d.accel_bias_step_sigma, 3e-3 * std::sqrt(0.005), 1e-15);
  io::ImuNoise ideal = EurocNoise();
  ideal.gyroscope_noise_density = 0.0;
  EXPECT_EQ(Discretise(ideal, 0.005).gyro_sample_sigma, 0.0);  // a simulator's ideal IMU
  EXPECT_THROW(CheckImuNoise(ideal), std::invalid_argument);   // but no solver weight 1 / 0
  io::ImuNoise bad = EurocNoise();
  bad.accelerometer_random_walk = -1e-3;
  EXPECT_THROW(Discretise(bad, 0.005), std::invalid_argument);
  EXPECT_THROW(Discretise(EurocNoise(), 0.0), std::invalid_argument);
}

TEST(ImuStep, SqrtInformationWhitensTheStatedCovariance) {
  const double dt = 0.005;
  const auto w = ImuStepSqrtInformation(EurocNoise(), dt);
  const Eigen::Matrix<double, 15, 15> cov = (w.transpose() * w).inverse();
  const double sa2 = 4e-6;
  EXPECT_NEAR(cov(6, 6), sa2 * dt, 1e-12 * sa2 * dt);                         // velocity
  EXPECT_NEAR(cov(3, 3), sa2 * dt * dt * dt / 3, 1e-8 * sa2 * dt * dt * dt);  // position
  EXPECT_NEAR(cov(3, 6), sa2 * dt * dt / 2, 1e-8 * sa2 * dt * dt);
  EXPECT_NEAR(cov(0, 0), 1.6968e-4 * 1.6968e-4 * dt, 1e-8 * cov(0, 0));
}

// Constant angular rate and constant world acceleration: the midpoint step is exact, so the
// residual of the true states vanishes.
TEST(ImuStep, ResidualVanishesOnExactConstantRateMotion) {
  const double dt = 0.005, g = 9.81;
  const Vector3d w(0.3, -0.5, 0.8), a_w(0.4, -0.2, 0.1);
  const Quaterniond r0 = so3::Exp<double>(Vector3d(0.1, 0.2, -0.3));
  const Quaterniond r1 = r0 * so3::Exp<double>(Vector3d(w * dt));
  const Vector3d p0(1, 2, 3), v0(0.5, -0.1, 0.2);
  const Vector3d g_w(0, 0, -g);
  const Vector3d bg(0.01, 0.02, -0.01), ba(0.1, -0.05, 0.02);
  // Specific force in the body frame changes with R(t); the midpoint rule uses the mean of the
  // endpoint samples and R at the middle, exact to O(dt^3) here.
  const Vector3d f0 = r0.conjugate() * (a_w - g_w) + ba, f1 = r1.conjugate() * (a_w - g_w) + ba;
  const std::array<double, 4> q0{r0.x(), r0.y(), r0.z(), r0.w()}, q1{r1.x(), r1.y(), r1.z(), r1.w()};
  std::array<double, 12> s0, s1;
  const Vector3d p1 = p0 + v0 * dt + 0.5 * a_w * dt * dt, v1 = v0 + a_w * dt;
  for (int c = 0; c < 3; ++c) {
    s0[c] = p0[c];
    s0[3 + c] = v0[c];
    s0[6 + c] = bg[c];
    s0[9 + c] = ba[c];
    s1[c] = p1[c];
    s1[3 + c] = v1[c];
    s1[6 + c] = bg[c];
    s1[9 + c] = ba[c];
  }
  const std::array<double, 4> qg{0, 0, 0, 1};
  ImuStepResidual step(w + bg, w + bg, f0, f1, dt, g, Eigen::Matrix<double, 15, 15>::Identity());
  Eigen::Matrix<double, 15, 1> r;
  step.Raw(q0.data(), s0.data(), q1.data(), s1.data(), qg.data(), &r);
  EXPECT_LT(r.segment<3>(0).norm(), 1e-12);
  EXPECT_LT(r.segment<3>(3).norm(), 1e-9);  // m
  EXPECT_LT(r.segment<3>(6).norm(), 1e-6);  // m/s (midpoint rule: O(dt^3) per step)
  EXPECT_LT(r.tail<6>().norm(), 1e-15);
}

}  // namespace
}  // namespace eurocalib::imu
