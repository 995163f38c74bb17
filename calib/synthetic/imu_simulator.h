// IMU measurements from a trajectory with the paper's sensor model (Burri et al. 2016, eqs 6-8):
//   omega_meas = omega_body + b_g + n_g,      a_meas = R_WB^T (a_W - g_W) + b_a + n_a,
//   db_g/dt = w_g,  db_a/dt = w_a,
// n and w white with the continuous-time densities of imu0/sensor.yaml. Discretised for the
// sample period dt: n ~ N(0, (density / sqrt(dt))^2) per sample, and the bias takes a step
// ~ N(0, (random_walk * sqrt(dt))^2) between samples.
//
// Optionally a bias instability on top, per axis a first-order Gauss-Markov process (below). It
// draws from its own random stream, so switching it on leaves the white noise and random walk
// of a seed as they were, and with it off (the default) the output is what it always was.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "calib/core/time.h"
#include "calib/io/sensor_yaml.h"
#include "calib/synthetic/random.h"
#include "calib/synthetic/trajectory.h"

namespace eurocalib::synthetic {

// Per axis (gyro x y z [rad/s], accel x y z [m/s^2]) a first-order Gauss-Markov process
//   db/dt = -b / T + w,   E[w(t) w(s)] = (2 sigma^2 / T) delta(t - s),
// stationary standard deviation sigma, correlation time T. Sampled exactly at period dt:
//   b_{k+1} = phi b_k + sigma sqrt(1 - phi^2) n_k,   phi = exp(-dt / T),   n_k ~ N(0, 1),
// with b_0 drawn from the stationary N(0, sigma^2). Its Allan variance (continuous time) is
//   AVAR(tau) = (2 sigma^2 T / tau) [1 - (T / (2 tau)) (3 - 4 e^{-tau/T} + e^{-2 tau/T})]:
// a random walk of density sqrt(2 / T) sigma for tau << T, white noise of density
// sigma sqrt(2 T) for tau >> T, the hump between them the "flat" bias-instability region.
struct BiasInstability {
  Eigen::Matrix<double, 6, 1> sigma = Eigen::Matrix<double, 6, 1>::Zero();  // 0: off on that axis
  Eigen::Matrix<double, 6, 1> correlation_time_s = Eigen::Matrix<double, 6, 1>::Constant(100.0);
  bool enabled() const { return (sigma.array() > 0).any(); }
  void Check() const;  // throws std::invalid_argument: sigma >= 0, T > 0, finite
};

class GaussMarkovBias {
 public:
  GaussMarkovBias(const BiasInstability& process, double dt_s, std::uint64_t seed);
  const Eigen::Matrix<double, 6, 1>& value() const { return b_; }
  void Step();

 private:
  Eigen::Matrix<double, 6, 1> phi_, drive_, b_;
  Rng rng_;
};

struct ImuSimulation {
  std::vector<TimestampNs> t_ns;
  Eigen::MatrixXd measurements;  // rows: samples; cols: w xyz [rad/s], a xyz [m/s^2]
  Eigen::MatrixXd true_rates;    // same layout, noise- and bias-free
  Eigen::MatrixX3d gyro_bias;    // true bias at each sample (random walk + instability), rad/s
  Eigen::MatrixX3d accel_bias;   // m/s^2
};

// Samples at t0_ns + k * period_ns, k = 0..n-1; trajectory time is (t - trajectory_t0_ns) in s.
ImuSimulation SimulateImu(const SinusoidTrajectory& trajectory, TimestampNs trajectory_t0_ns,
                          TimestampNs t0_ns, TimestampNs period_ns, int num_samples,
                          const Eigen::Vector3d& gravity_world, const io::ImuNoise& noise,
                          const Eigen::Vector3d& initial_gyro_bias, const Eigen::Vector3d& initial_accel_bias,
                          std::uint64_t seed, const BiasInstability& instability = {});

}  // namespace eurocalib::synthetic
