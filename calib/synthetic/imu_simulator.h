// IMU measurements from a trajectory with the paper's sensor model (Burri et al. 2016, eqs 6-8):
//   omega_meas = omega_body + b_g + n_g,      a_meas = R_WB^T (a_W - g_W) + b_a + n_a,
//   db_g/dt = w_g,  db_a/dt = w_a,
// n and w white with the continuous-time densities of imu0/sensor.yaml. Discretised for the
// sample period dt: n ~ N(0, (density / sqrt(dt))^2) per sample, and the bias takes a step
// ~ N(0, (random_walk * sqrt(dt))^2) between samples.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "calib/core/time.h"
#include "calib/io/sensor_yaml.h"
#include "calib/synthetic/trajectory.h"

namespace eurocalib::synthetic {

struct ImuSimulation {
  std::vector<TimestampNs> t_ns;
  Eigen::MatrixXd measurements;  // rows: samples; cols: w xyz [rad/s], a xyz [m/s^2]
  Eigen::MatrixXd true_rates;    // same layout, noise- and bias-free
  Eigen::MatrixX3d gyro_bias;    // true bias at each sample, rad/s
  Eigen::MatrixX3d accel_bias;   // m/s^2
};

// Samples at t0_ns + k * period_ns, k = 0..n-1; trajectory time is (t - trajectory_t0_ns) in s.
ImuSimulation SimulateImu(const SinusoidTrajectory& trajectory, TimestampNs trajectory_t0_ns,
                          TimestampNs t0_ns, TimestampNs period_ns, int num_samples,
                          const Eigen::Vector3d& gravity_world, const io::ImuNoise& noise,
                          const Eigen::Vector3d& initial_gyro_bias,
                          const Eigen::Vector3d& initial_accel_bias, std::uint64_t seed);

}  // namespace eurocalib::synthetic
