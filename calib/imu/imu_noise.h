// Discretisation of the continuous-time IMU noise model of sensor.yaml (field notes, Kalibr).
//
// sensor.yaml states densities: white noise sigma_c [unit / sqrt(Hz)] and bias random walk
// sigma_b [unit / s / sqrt(Hz)]. Over a sample period dt a white-noise sample has standard deviation
// sigma_c / sqrt(dt), and the bias changes by a random step of standard deviation sigma_b * sqrt(dt).
// Integrating continuous white noise of density sigma_c over dt gives a change of standard
// deviation sigma_c * sqrt(dt) (rotation from gyro noise, velocity from accelerometer noise).
#pragma once

#include "calib/io/sensor_yaml.h"

namespace eurocalib::imu {

struct DiscreteImuNoise {
  double gyro_sample_sigma = 0.0;      // rad/s, one sample
  double accel_sample_sigma = 0.0;     // m/s^2, one sample
  double gyro_bias_step_sigma = 0.0;   // rad/s, bias change over dt
  double accel_bias_step_sigma = 0.0;  // m/s^2, bias change over dt
};

// Throws std::invalid_argument when a density is not finite and positive. Solvers weight
// residuals by 1 / sigma and call this first; a simulator may use zero densities (an ideal IMU).
void CheckImuNoise(const io::ImuNoise& noise);
// Throws std::invalid_argument when a density is negative or not finite, or dt <= 0.
DiscreteImuNoise Discretise(const io::ImuNoise& noise, double dt_s);

}  // namespace eurocalib::imu
