#include "calib/imu/imu_noise.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace eurocalib::imu {
namespace {
void Check(double v, const char* name, bool zero_allowed) {
  if (!std::isfinite(v) || v < 0.0 || (v == 0.0 && !zero_allowed)) {
    throw std::invalid_argument(
        std::string("IMU noise: ") + name + " = " + std::to_string(v) +
        (zero_allowed ? " (expected a finite value >= 0)" : " (expected a finite value > 0)"));
  }
}
void CheckAll(const io::ImuNoise& noise, bool zero_allowed) {
  Check(noise.gyroscope_noise_density, "gyroscope_noise_density", zero_allowed);
  Check(noise.gyroscope_random_walk, "gyroscope_random_walk", zero_allowed);
  Check(noise.accelerometer_noise_density, "accelerometer_noise_density", zero_allowed);
  Check(noise.accelerometer_random_walk, "accelerometer_random_walk", zero_allowed);
}
}  // namespace

void CheckImuNoise(const io::ImuNoise& noise) { CheckAll(noise, false); }

DiscreteImuNoise Discretise(const io::ImuNoise& noise, double dt_s) {
  CheckAll(noise, true);
  Check(dt_s, "sample period dt", false);
  DiscreteImuNoise d;
  d.gyro_sample_sigma = noise.gyroscope_noise_density / std::sqrt(dt_s);
  d.accel_sample_sigma = noise.accelerometer_noise_density / std::sqrt(dt_s);
  d.gyro_bias_step_sigma = noise.gyroscope_random_walk * std::sqrt(dt_s);
  d.accel_bias_step_sigma = noise.accelerometer_random_walk * std::sqrt(dt_s);
  return d;
}

}  // namespace eurocalib::imu
