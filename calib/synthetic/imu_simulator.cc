#include "calib/synthetic/imu_simulator.h"

#include <cmath>
#include <stdexcept>

#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {

void BiasInstability::Check() const {
  for (int i = 0; i < 6; ++i) {
    if (!(sigma[i] >= 0) || !std::isfinite(sigma[i]))
      throw std::invalid_argument("bias instability sigma must be finite and >= 0");
    if (!(correlation_time_s[i] > 0) || !std::isfinite(correlation_time_s[i])) {
      throw std::invalid_argument("bias instability correlation time must be finite and > 0 s");
    }
  }
}

GaussMarkovBias::GaussMarkovBias(const BiasInstability& process, double dt_s, std::uint64_t seed)
    : rng_(seed) {
  process.Check();
  if (!(dt_s > 0)) throw std::invalid_argument("sample period must be > 0");
  for (int i = 0; i < 6; ++i) {
    phi_[i] = std::exp(-dt_s / process.correlation_time_s[i]);
    drive_[i] = process.sigma[i] * std::sqrt(-std::expm1(-2.0 * dt_s / process.correlation_time_s[i]));
    b_[i] = process.sigma[i] * rng_.Normal();
  }
}

void GaussMarkovBias::Step() {
  for (int i = 0; i < 6; ++i) b_[i] = phi_[i] * b_[i] + drive_[i] * rng_.Normal();
}

ImuSensorModel ImuSensorModel::FromNoise(const io::ImuNoise& noise) {
  ImuSensorModel m;
  m.noise_density.head<3>().setConstant(noise.gyroscope_noise_density);
  m.noise_density.tail<3>().setConstant(noise.accelerometer_noise_density);
  m.random_walk.head<3>().setConstant(noise.gyroscope_random_walk);
  m.random_walk.tail<3>().setConstant(noise.accelerometer_random_walk);
  return m;
}

void ImuSensorModel::Check() const {
  const bool densities_ok = noise_density.allFinite() && random_walk.allFinite() &&
                            (noise_density.array() >= 0).all() && (random_walk.array() >= 0).all();
  if (!densities_ok) throw std::invalid_argument("IMU noise densities must be finite and >= 0");
  if (!gyro_bias0.allFinite() || !accel_bias0.allFinite() || !gyro_matrix.allFinite() ||
      !accel_matrix.allFinite()) {
    throw std::invalid_argument("IMU biases and intrinsics must be finite");
  }
  instability.Check();
}

ImuSensor::ImuSensor(const ImuSensorModel& model, double dt_s, std::uint64_t noise_seed,
                     std::uint64_t instability_seed)
    : model_(model), rng_(noise_seed), instability_(model.instability, dt_s, instability_seed) {
  model.Check();
  // imu_noise.h's discretisation, per axis.
  white_sigma_ = model.noise_density / std::sqrt(dt_s);
  step_sigma_ = model.random_walk * std::sqrt(dt_s);
  random_walk_bias_ << model.gyro_bias0, model.accel_bias0;
}

Vector6d ImuSensor::Measure(const Vector6d& truth) {
  last_bias_ = random_walk_bias_;
  if (model_.instability.enabled()) {
    last_bias_ += instability_.value();
    instability_.Step();
  }
  Vector6d m;
  m << model_.gyro_matrix * truth.head<3>(), model_.accel_matrix * truth.tail<3>();
  // (truth + bias) + noise, in this order: the generator's samples of a seed stay the same bits.
  for (int i = 0; i < 6; ++i) m[i] = m[i] + last_bias_[i] + white_sigma_[i] * rng_.Normal();
  for (int i = 0; i < 6; ++i) random_walk_bias_[i] += step_sigma_[i] * rng_.Normal();
  return m;
}

ImuSimulation MeasureImu(const Eigen::MatrixXd& true_rates, TimestampNs t0_ns, TimestampNs period_ns,
                         const ImuSensorModel& sensor, std::uint64_t seed) {
  if (period_ns <= 0) throw std::invalid_argument("IMU period must be positive");
  if (true_rates.cols() != 6) throw std::invalid_argument("IMU true rates must have 6 columns");
  const Eigen::Index n = true_rates.rows();
  ImuSimulation sim;
  sim.true_rates = true_rates;
  sim.t_ns.resize(n);
  sim.measurements.resize(n, 6);
  sim.gyro_bias.resize(n, 3);
  sim.accel_bias.resize(n, 3);
  // The instability's stream: a different seed of the same generator family.
  std::uint64_t instability_seed = seed ^ 0x6a09e667f3bcc909ull;
  ImuSensor imu(sensor, period_ns * 1e-9, seed, SplitMix64(instability_seed));
  for (Eigen::Index k = 0; k < n; ++k) {
    sim.t_ns[k] = t0_ns + k * period_ns;
    sim.measurements.row(k) = imu.Measure(true_rates.row(k).transpose()).transpose();
    sim.gyro_bias.row(k) = imu.last_bias().head<3>().transpose();
    sim.accel_bias.row(k) = imu.last_bias().tail<3>().transpose();
  }
  return sim;
}

ImuSimulation SimulateImu(const ImuMotion& motion, TimestampNs motion_t0_ns, TimestampNs t0_ns,
                          TimestampNs period_ns, int num_samples, const Eigen::Vector3d& gravity_world,
                          const ImuSensorModel& sensor, std::uint64_t seed) {
  if (period_ns <= 0 || num_samples < 0) throw std::invalid_argument("IMU period and count must be positive");
  Eigen::MatrixXd true_rates(num_samples, 6);
  for (int k = 0; k < num_samples; ++k) {
    const ImuKinematics s = motion.Kinematics(SecondsSince(t0_ns + k * period_ns, motion_t0_ns));
    const Eigen::Vector3d f = s.world_from_body.conjugate() * (s.acceleration_world - gravity_world);
    true_rates.row(k) << s.angular_velocity_body.transpose(), f.transpose();
  }
  return MeasureImu(true_rates, t0_ns, period_ns, sensor, seed);
}

}  // namespace eurocalib::synthetic
