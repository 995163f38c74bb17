#include "calib/synthetic/imu_simulator.h"

#include <cmath>
#include <stdexcept>

#include "calib/imu/imu_noise.h"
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

ImuSimulation SimulateImu(const SinusoidTrajectory& trajectory, TimestampNs trajectory_t0_ns,
                          TimestampNs t0_ns, TimestampNs period_ns, int num_samples,
                          const Eigen::Vector3d& gravity_world, const io::ImuNoise& noise,
                          const Eigen::Vector3d& initial_gyro_bias, const Eigen::Vector3d& initial_accel_bias,
                          std::uint64_t seed, const BiasInstability& instability) {
  if (period_ns <= 0 || num_samples < 0) throw std::invalid_argument("IMU period and count must be positive");
  ImuSimulation sim;
  sim.t_ns.resize(num_samples);
  sim.measurements.resize(num_samples, 6);
  sim.true_rates.resize(num_samples, 6);
  sim.gyro_bias.resize(num_samples, 3);
  sim.accel_bias.resize(num_samples, 3);
  const double dt = period_ns * 1e-9;
  const imu::DiscreteImuNoise d = imu::Discretise(noise, dt);
  const double sigma_g = d.gyro_sample_sigma, sigma_a = d.accel_sample_sigma;
  const double step_g = d.gyro_bias_step_sigma, step_a = d.accel_bias_step_sigma;
  Rng rng(seed);
  // The instability's stream: a different seed of the same generator family.
  std::uint64_t gm_seed = seed ^ 0x6a09e667f3bcc909ull;
  GaussMarkovBias gm(instability, dt, SplitMix64(gm_seed));
  const bool with_gm = instability.enabled();
  Eigen::Vector3d bg = initial_gyro_bias, ba = initial_accel_bias;
  for (int k = 0; k < num_samples; ++k) {
    const TimestampNs t = t0_ns + k * period_ns;
    const BodyState s = trajectory.State(SecondsSince(t, trajectory_t0_ns));
    const Eigen::Vector3d w = s.angular_velocity_body;
    const Eigen::Vector3d f = s.world_from_body.rotation.conjugate() * (s.acceleration_world - gravity_world);
    sim.t_ns[k] = t;
    sim.true_rates.row(k) << w.transpose(), f.transpose();
    Eigen::Vector3d bg_k = bg, ba_k = ba;
    if (with_gm) {
      bg_k += gm.value().head<3>();
      ba_k += gm.value().tail<3>();
      gm.Step();
    }
    sim.gyro_bias.row(k) = bg_k.transpose();
    sim.accel_bias.row(k) = ba_k.transpose();
    Eigen::Vector3d ng, na;
    for (int i = 0; i < 3; ++i) ng[i] = sigma_g * rng.Normal();
    for (int i = 0; i < 3; ++i) na[i] = sigma_a * rng.Normal();
    sim.measurements.row(k) << (w + bg_k + ng).transpose(), (f + ba_k + na).transpose();
    for (int i = 0; i < 3; ++i) bg[i] += step_g * rng.Normal();
    for (int i = 0; i < 3; ++i) ba[i] += step_a * rng.Normal();
  }
  return sim;
}

}  // namespace eurocalib::synthetic
