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

// Out of line: the autodiff cost function is instantiated here once, not in every includer.
ceres::CostFunction* ImuStepResidual::Create(const Eigen::Vector3d& gyro_k, const Eigen::Vector3d& gyro_k1,
                                             const Eigen::Vector3d& accel_k, const Eigen::Vector3d& accel_k1,
                                             double dt, double gravity_magnitude,
                                             const Eigen::Matrix<double, 15, 15>& sqrt_information) {
  return new ceres::AutoDiffCostFunction<ImuStepResidual, 15, 4, 12, 4, 12, 4>(
      new ImuStepResidual(gyro_k, gyro_k1, accel_k, accel_k1, dt, gravity_magnitude, sqrt_information));
}

}  // namespace eurocalib::imu
