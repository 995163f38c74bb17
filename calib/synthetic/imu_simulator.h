// The one IMU simulator: measurements of a motion through the paper's sensor model (Burri et al.
// 2016, eqs 6-8), extended by the scale-misalignment intrinsics of calib/imu/imu_intrinsics.h:
//   omega_meas = M_g omega_body + b_g + n_g,      a_meas = M_a R_WB^T (a_W - g_W) + b_a + n_a,
//   db_g/dt = w_g,  db_a/dt = w_a,
// n and w white with continuous-time densities (sensor.yaml's four numbers, or one per axis).
// Discretised for the sample period dt (calib/imu/imu_noise.h): n ~ N(0, (density / sqrt(dt))^2)
// per sample, and the bias takes a step ~ N(0, (random_walk * sqrt(dt))^2) between samples.
//
// Optionally a bias instability on top, per axis a first-order Gauss-Markov process (below). It
// draws from its own random stream, so switching it on leaves the white noise and random walk
// of a seed as they were, and with it off (the default) the output is what it always was.
//
// The truth is an ImuMotion (trajectory.h): anything that gives R_WB, omega_body and a_W at a time (the
// generator's SinusoidTrajectory, a test's spline). The scene (trajectory, sample times, gravity)
// belongs to the caller; the sensor (noise, biases, intrinsics) to ImuSensorModel.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/time.h"
#include "calib/io/sensor_yaml.h"
#include "calib/synthetic/random.h"
#include "calib/synthetic/trajectory.h"

namespace eurocalib::synthetic {

using Vector6d = Eigen::Matrix<double, 6, 1>;

// Per axis (gyro x y z [rad/s], accel x y z [m/s^2]) a first-order Gauss-Markov process
//   db/dt = -b / T + w,   E[w(t) w(s)] = (2 sigma^2 / T) delta(t - s),
// stationary standard deviation sigma, correlation time T. Sampled exactly at period dt:
//   b_{k+1} = phi b_k + sigma sqrt(1 - phi^2) n_k,   phi = exp(-dt / T),   n_k ~ N(0, 1),
// with b_0 drawn from the stationary N(0, sigma^2). Its Allan variance (continuous time) is
//   AVAR(tau) = (2 sigma^2 T / tau) [1 - (T / (2 tau)) (3 - 4 e^{-tau/T} + e^{-2 tau/T})]:
// a random walk of density sqrt(2 / T) sigma for tau << T, white noise of density
// sigma sqrt(2 T) for tau >> T, the hump between them the "flat" bias-instability region.
struct BiasInstability {
  Vector6d sigma = Vector6d::Zero();  // 0: off on that axis
  Vector6d correlation_time_s = Vector6d::Constant(100.0);
  bool enabled() const { return (sigma.array() > 0).any(); }
  void Check() const;  // throws std::invalid_argument: sigma >= 0, T > 0, finite
};

class GaussMarkovBias {
 public:
  GaussMarkovBias(const BiasInstability& process, double dt_s, std::uint64_t seed);
  const Vector6d& value() const { return b_; }
  void Step();

 private:
  Vector6d phi_, drive_, b_;
  Rng rng_;
};

// The sensor: its error processes per axis (gyro x y z, accel x y z) and its intrinsics.
struct ImuSensorModel {
  Vector6d noise_density = Vector6d::Zero();              // white noise [unit sqrt(s)]; 0: none on that axis
  Vector6d random_walk = Vector6d::Zero();                // bias random walk [unit / sqrt(s)]
  BiasInstability instability;                            // off by default
  Eigen::Vector3d gyro_bias0 = Eigen::Vector3d::Zero();   // bias at the first sample, rad/s
  Eigen::Vector3d accel_bias0 = Eigen::Vector3d::Zero();  // m/s^2
  // Scale-misalignment intrinsics (identity: a calibrated IMU), applied to the true signal.
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();

  // sensor.yaml's four densities, the same on the three axes of each sensor.
  static ImuSensorModel FromNoise(const io::ImuNoise& noise);
  void Check() const;  // throws std::invalid_argument: densities finite and >= 0, all finite
};

// The model sample by sample, for streams too long to hold (imu_static) and for SimulateImu. Each
// Measure() draws the white noise of six axes, then the random-walk steps of six axes, from the
// noise stream, and advances the instability on its own stream.
class ImuSensor {
 public:
  ImuSensor(const ImuSensorModel& model, double dt_s, std::uint64_t noise_seed,
            std::uint64_t instability_seed);
  // The measurement of one sample's true (omega_body, specific force); the biases then step on.
  Vector6d Measure(const Vector6d& truth);
  // The total bias (random walk + instability) in the last measurement.
  const Vector6d& last_bias() const { return last_bias_; }

 private:
  ImuSensorModel model_;
  Vector6d white_sigma_, step_sigma_, random_walk_bias_, last_bias_ = Vector6d::Zero();
  Rng rng_;
  GaussMarkovBias instability_;
};

struct ImuSimulation {
  std::vector<TimestampNs> t_ns;
  Eigen::MatrixXd measurements;  // rows: samples; cols: w xyz [rad/s], a xyz [m/s^2]
  Eigen::MatrixXd true_rates;    // same layout: omega_body and specific force, before M_g, M_a
  Eigen::MatrixX3d gyro_bias;    // true bias at each sample (random walk + instability), rad/s
  Eigen::MatrixX3d accel_bias;   // m/s^2
};

// Samples at t0_ns + k * period_ns, k = 0..n-1; motion time is (t - motion_t0_ns) in s. The noise
// stream is Rng(seed), the instability's a stream derived from it.
ImuSimulation SimulateImu(const ImuMotion& motion, TimestampNs motion_t0_ns, TimestampNs t0_ns,
                          TimestampNs period_ns, int num_samples, const Eigen::Vector3d& gravity_world,
                          const ImuSensorModel& sensor, std::uint64_t seed);

// The same sensor on given true rates (rows: omega_body xyz, specific force xyz) sampled every
// period_ns from t0_ns: what SimulateImu does after evaluating the motion.
ImuSimulation MeasureImu(const Eigen::MatrixXd& true_rates, TimestampNs t0_ns, TimestampNs period_ns,
                         const ImuSensorModel& sensor, std::uint64_t seed);

}  // namespace eurocalib::synthetic
