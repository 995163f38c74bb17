// `eurocalib synth --scenario imu_static`: hours of a motionless IMU, the recording an Allan
// analysis (`eurocalib imu-noise`) is made from, with the truth it should find.
//
// Per axis (gyro x y z, accel x y z) the samples are
//   y_k = f + b0 + b_rw(t_k) + b_gm(t_k) + n_k
// with f the true rate / specific force of a body at rest under a tilt (gyro 0; accel
// R_WB^T (0, 0, g), g = kDefaultGravityMagnitude; Earth rotation is not simulated), b0 a constant
// turn-on bias, b_rw a random walk of density K, b_gm a first-order Gauss-Markov bias
// instability and n white noise of density N (imu_simulator.h, ImuSensor), each axis with its own N, K,
// sigma and T drawn from the seed. The CSV is written as it is simulated (never held in memory;
// values rounded to 1e-9, which adds no visible noise) to a temp file renamed when complete.
//
// Writes OUT/mav0/imu0/{sensor.yaml, data.csv} (the sensor.yaml states EuRoC's nominal densities,
// as a datasheet would, not the truth), OUT/truth/mav0/imu0/sensor.yaml (the true densities, the
// largest of the three axes per sensor, the scalar imu-noise writes) and OUT/truth/truth.yaml
// with every per-axis value (data_specs/imu_noise_report.md, section imu_static).
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "calib/synthetic/generator.h"

namespace eurocalib::synthetic {

struct ImuStaticOptions {
  std::string output;  // OUT folder (created); an earlier synth output there is replaced
  std::uint64_t seed = 0;
  double duration_s = 3.0 * 3600;  // s
  double rate_hz = 200.0;
  bool bias_instability = true;  // false: white noise and random walk only
  void Check() const;            // throws std::invalid_argument
};

// progress(done_samples, total_samples) is called every ~1 s of simulated data x 2^16 samples;
// returning false or throwing aborts (the partial CSV is removed). Returns the same summary as the
// other scenarios (no cameras, no tracker).
SynthSummary GenerateImuStatic(const ImuStaticOptions& options,
                               const std::function<bool(std::int64_t, std::int64_t)>& progress = nullptr);

}  // namespace eurocalib::synthetic
