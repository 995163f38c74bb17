#include "calib/imu/imu_residuals.h"

#include <Eigen/Cholesky>

#include "calib/imu/imu_noise.h"

namespace eurocalib::imu {

Eigen::Matrix<double, 15, 15> ImuStepSqrtInformation(const io::ImuNoise& noise, double dt) {
  CheckImuNoise(noise);
  Eigen::Matrix<double, 15, 15> cov = Eigen::Matrix<double, 15, 15>::Zero();
  const double sg2 = noise.gyroscope_noise_density * noise.gyroscope_noise_density;
  const double sa2 = noise.accelerometer_noise_density * noise.accelerometer_noise_density;
  const double sbg2 = noise.gyroscope_random_walk * noise.gyroscope_random_walk;
  const double sba2 = noise.accelerometer_random_walk * noise.accelerometer_random_walk;
  for (int i = 0; i < 3; ++i) {
    cov(i, i) = sg2 * dt;
    cov(3 + i, 3 + i) = sa2 * dt * dt * dt / 3.0;
    cov(3 + i, 6 + i) = cov(6 + i, 3 + i) = sa2 * dt * dt / 2.0;
    cov(6 + i, 6 + i) = sa2 * dt;
    cov(9 + i, 9 + i) = sbg2 * dt;
    cov(12 + i, 12 + i) = sba2 * dt;
  }
  // W with W^T W = cov^-1: cov = L L^T  =>  W = L^-1.
  const Eigen::Matrix<double, 15, 15> l = cov.llt().matrixL();
  return l.triangularView<Eigen::Lower>().solve(Eigen::Matrix<double, 15, 15>::Identity());
}

}  // namespace eurocalib::imu
