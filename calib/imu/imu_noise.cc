#include "calib/imu/imu_noise.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace eurocalib::imu {
namespace {
void CheckPositive(double v, const char* name) {
  if (!std::isfinite(v) || v <= 0.0) {
    throw std::invalid_argument(std::string("IMU noise: ") + name + " = " + std::to_string(v) +
                                " (expected a finite value > 0)");
  }
}
}  // namespace

void CheckImuNoise(const io::ImuNoise& noise) {
  CheckPositive(noise.gyroscope_noise_density, "gyroscope_noise_density");
  CheckPositive(noise.gyroscope_random_walk, "gyroscope_random_walk");
  CheckPositive(noise.accelerometer_noise_density, "accelerometer_noise_density");
  CheckPositive(noise.accelerometer_random_walk, "accelerometer_random_walk");
}

DiscreteImuNoise Discretise(const io::ImuNoise& noise, double dt_s) {
  CheckImuNoise(noise);
  CheckPositive(dt_s, "sample period dt");
  DiscreteImuNoise d;
  d.gyro_sample_sigma = noise.gyroscope_noise_density / std::sqrt(dt_s);
  d.accel_sample_sigma = noise.accelerometer_noise_density / std::sqrt(dt_s);
  d.gyro_bias_step_sigma = noise.gyroscope_random_walk * std::sqrt(dt_s);
  d.accel_bias_step_sigma = noise.accelerometer_random_walk * std::sqrt(dt_s);
  return d;
}

}  // namespace eurocalib::imu
