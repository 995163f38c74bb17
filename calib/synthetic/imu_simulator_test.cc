#include "calib/synthetic/imu_simulator.h"

#include <gtest/gtest.h>

#include "calib/core/constants.h"

namespace eurocalib::synthetic {
namespace {

SinusoidTrajectory Wobble() {
  SinusoidTrajectory tr;
  tr.position_terms.push_back({Eigen::Vector3d(0.3, -0.2, 0.1), 4.0, 0.3});
  tr.rotation_terms.push_back({Eigen::Vector3d(0.5, 0.2, -0.3), 3.0, 1.0});
  return tr;
}

// Noise-free, the sensor is exactly w_meas = M_g w + b_g and a_meas = M_a f + b_a.
TEST(ImuSimulator, NoiseFreeSamplesAreTheIntrinsicsAppliedToTheTruthPlusBias) {
  ImuSensorModel sensor;
  sensor.gyro_matrix << 1.01, 0.0, 0.0, -0.003, 0.99, 0.0, 0.007, -0.002, 1.008;
  sensor.accel_matrix << 1.01, 0.005, -0.004, -0.002, 0.993, 0.006, 0.003, -0.007, 1.007;
  sensor.gyro_bias0 << 0.01, -0.02, 0.015;
  sensor.accel_bias0 << 0.1, -0.05, 0.08;
  const Eigen::Vector3d g(0, 0, -kDefaultGravityMagnitude);
  const ImuSimulation sim = SimulateImu(Wobble(), 0, 0, 5'000'000, 400, g, sensor, 3);
  const double round_off = 1e-12;
  for (int k = 0; k < 400; ++k) {
    const Eigen::Vector3d w = sim.true_rates.row(k).head<3>().transpose();
    const Eigen::Vector3d f = sim.true_rates.row(k).tail<3>().transpose();
    EXPECT_LT(
        (sim.measurements.row(k).head<3>().transpose() - (sensor.gyro_matrix * w + sensor.gyro_bias0)).norm(),
        round_off);
    EXPECT_LT((sim.measurements.row(k).tail<3>().transpose() - (sensor.accel_matrix * f + sensor.accel_bias0))
                  .norm(),
              round_off);
  }
  // The truth is the motion's: omega_body and R^T (a - g).
  const ImuKinematics s = Wobble().Kinematics(1.0);
  EXPECT_LT((sim.true_rates.row(200).head<3>().transpose() - s.angular_velocity_body).norm(), round_off);
  EXPECT_LT((sim.true_rates.row(200).tail<3>().transpose() -
             s.world_from_body.conjugate() * (s.acceleration_world - g))
                .norm(),
            round_off);
}

// SimulateImu is MeasureImu on the motion's true rates: the same draws, whatever the truth's source.
TEST(ImuSimulator, MeasuringGivenRatesDrawsTheSameErrorsAsSimulatingTheMotion) {
  ImuSensorModel sensor = ImuSensorModel::FromNoise({1.7e-4, 2e-5, 2e-3, 3e-3});
  sensor.instability.sigma.setConstant(1e-3);
  sensor.instability.correlation_time_s.setConstant(10.0);
  const ImuSimulation a =
      SimulateImu(Wobble(), 0, 7, 5'000'000, 300, Eigen::Vector3d(0, 0, -9.8), sensor, /*seed=*/21);
  const ImuSimulation b = MeasureImu(a.true_rates, 7, 5'000'000, sensor, /*seed=*/21);
  EXPECT_EQ(a.t_ns, b.t_ns);
  EXPECT_EQ(a.measurements, b.measurements);
  EXPECT_EQ(a.gyro_bias, b.gyro_bias);
  // Per axis densities: an axis with none has no white noise, only its (zero) random walk.
  sensor.noise_density[1] = 0.0;
  sensor.random_walk[1] = 0.0;
  sensor.instability.sigma[1] = 0.0;
  const ImuSimulation c = MeasureImu(a.true_rates, 7, 5'000'000, sensor, 21);
  EXPECT_EQ(c.measurements.col(1), a.true_rates.col(1));
  EXPECT_NE(c.measurements.col(0), a.true_rates.col(0));
}

TEST(ImuSimulator, RejectsNegativeOrNonFiniteDensities) {
  ImuSensorModel sensor;
  sensor.noise_density[4] = -1e-3;
  EXPECT_THROW(sensor.Check(), std::invalid_argument);
  sensor.noise_density[4] = 0.0;
  sensor.gyro_matrix(0, 0) = std::nan("");
  EXPECT_THROW(MeasureImu(Eigen::MatrixXd::Zero(3, 6), 0, 1, sensor, 1), std::invalid_argument);
}

}  // namespace
}  // namespace eurocalib::synthetic
