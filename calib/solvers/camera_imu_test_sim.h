// The synthetic camera-IMU problem of the solver's tests (camera_imu_test.cc,
// camera_imu_model_test.cc): a truth trajectory with exact rates and accelerations, and the
// IMU samples (from the library's simulator, calib/synthetic/imu_simulator.h) and corner
// detections it gives with EuRoC noise. Several test binaries, so that ctest runs them side by side.
#pragma once

#include <cmath>
#include <random>
#include <vector>

#include "calib/core/constants.h"
#include "calib/core/so3.h"
#include "calib/io/target_yaml.h"
#include "calib/solvers/camera_imu.h"
#include "calib/spline/bspline.h"
#include "calib/synthetic/imu_simulator.h"

namespace eurocalib::solvers::camera_imu_test {

inline constexpr double kG = kDefaultGravityMagnitude;

// A smooth truth trajectory as quintic splines (knots 0.05 s apart, sampled from sinusoids), so
// that rates and accelerations are exact; the estimator uses a cubic spline with other knots.
struct Truth {
  spline::So3Spline<6> rot;
  spline::RdSpline<6, 3> pos;
  Rigid3d body_from_cam;
  double offset = 0.0;
  Eigen::Vector3d gravity_w{0.0, -kG, 0.0};  // vertical board: y up
  Eigen::Vector3d bg{0.002, -0.003, 0.001}, ba{0.05, -0.03, 0.08};
  // IMU intrinsics as the scale-misalignment model states them: w_meas = M_g w + b_g,
  // a_meas = M_a f + b_a (M_a lower triangular).
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();
};

// The truth as the IMU simulator reads it: the spline's rotation, body rate and acceleration.
struct SplineMotion : synthetic::ImuMotion {
  explicit SplineMotion(const Truth& t) : truth(t) {}
  synthetic::ImuKinematics Kinematics(double t) const override {
    synthetic::ImuKinematics k;
    truth.rot.Evaluate(t, &k.world_from_body, &k.angular_velocity_body);
    k.acceleration_world = truth.pos.Evaluate(t, 2);
    return k;
  }
  const Truth& truth;
};

// Errors are bounded in units of the std the solver states: a scalar N(0, 1) draw exceeds 4 with
// probability 6e-5 (a norm against sqrt of the covariance's trace rarer still), so the bounds
// hold whatever the seed and an error of 6 std still fails. Beside them the tests bound the
// stated std itself (the precision the scene supports, ~1.3x its value over seeds), so that an
// inflated std cannot meet them.
inline constexpr double kMaxSigmas = 4.0;

// The result's totals in the units the tolerances are stated in.
inline double RotationStdDeg(const CameraImuCameraResult& c) { return c.rotation_std_total * kDegPerRad; }
inline double TranslationStdMm(const CameraImuCameraResult& c) { return c.translation_std_total * 1e3; }

inline Truth MakeTruth(double duration, double offset, std::mt19937* rng) {
  Truth t;
  t.offset = offset;
  // EuRoC-like camera mounting: x_cam ~ -y_body, y_cam ~ x_body.
  Eigen::Matrix3d r_bc;
  r_bc << 0.0148655, -0.9998809, 0.0041403, 0.9995572, 0.0149672, 0.0257155, -0.0257744, 0.0037562, 0.9996607;
  t.body_from_cam = Rigid3d(Eigen::Quaterniond(r_bc), Eigen::Vector3d(-0.0216, -0.0647, 0.0098));
  // The camera looks at the board (-z of the target) from 1 m: R_WC0 = diag(1, -1, -1).
  const Eigen::Matrix3d r_wc0 = Eigen::Vector3d(1, -1, -1).asDiagonal();
  const Eigen::Quaterniond q_wb0(r_wc0 * t.body_from_cam.rotation.toRotationMatrix().transpose());
  std::uniform_real_distribution<double> phase(0, 2 * M_PI);
  double ph[6];
  for (double& p : ph) p = phase(*rng);
  const double dt = 0.05;
  std::vector<Eigen::Quaterniond> qk;
  std::vector<Eigen::Vector3d> pk;
  for (double s = -0.6; s < duration + 1.0; s += dt) {
    const Eigen::Vector3d r(0.35 * std::sin(2 * M_PI * 0.37 * s + ph[0]),
                            0.35 * std::sin(2 * M_PI * 0.51 * s + ph[1]),
                            0.30 * std::sin(2 * M_PI * 0.29 * s + ph[2]));
    qk.push_back(so3::Exp<double>(r) * q_wb0);
    pk.emplace_back(0.33 + 0.15 * std::sin(2 * M_PI * 0.43 * s + ph[3]),
                    0.33 + 0.15 * std::sin(2 * M_PI * 0.61 * s + ph[4]),
                    1.0 + 0.15 * std::sin(2 * M_PI * 0.23 * s + ph[5]));
  }
  t.rot = spline::So3Spline<6>(-0.6, dt, qk);
  t.pos = spline::RdSpline<6, 3>(-0.6, dt, pk);
  return t;
}

// IMU at 200 Hz on [0, duration] (body clock), cameras at 20 Hz whose stamps are
// t_cam = t_body - offset, EuRoC noise, 0.3 px corner noise.
inline CameraImuInput Simulate(const Truth& truth, double duration, std::mt19937* rng) {
  CameraImuInput in;
  in.noise = {1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3};
  // The biases are constant (no random walk): the tests' scene, whose residual rms and bias
  // checks assume it; the solver's random-walk prior is then only conservative.
  synthetic::ImuSensorModel sensor = synthetic::ImuSensorModel::FromNoise(in.noise);
  sensor.random_walk.setZero();
  sensor.gyro_bias0 = truth.bg;
  sensor.accel_bias0 = truth.ba;
  sensor.gyro_matrix = truth.gyro_matrix;
  sensor.accel_matrix = truth.accel_matrix;
  const TimestampNs t0 = 1'400'000'000'000'000'000;
  const double imu_dt = 0.005;
  const int m = static_cast<int>(duration / imu_dt) + 1;
  const synthetic::ImuSimulation imu = synthetic::SimulateImu(
      SplineMotion(truth), t0, t0, /*period_ns=*/5'000'000, m, truth.gravity_w, sensor, /*seed=*/(*rng)());
  in.imu_t_ns = imu.t_ns;
  in.gyro = imu.measurements.leftCols<3>();
  in.accel = imu.measurements.rightCols<3>();
  std::normal_distribution<double> n01(0.0, 1.0);
  in.target_points = io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3).Points();
  CameraImuCameraInput cam;
  cam.name = "cam0";
  cam.model.width = 752;
  cam.model.height = 480;
  cam.model.params = {458.654,     457.296,    367.215,    248.375,
                      -0.28340811, 0.07395907, 0.00019359, 1.76187114e-05};
  const double pixel_sigma = 0.3;
  std::vector<Eigen::Vector2d> uv;
  // Camera frames whose body time falls inside the IMU span.
  for (int k = 0;; ++k) {
    const double t_cam = -truth.offset + 0.05 * k;
    const double tb = t_cam + truth.offset;
    if (tb > duration) break;
    if (tb < 0.0) continue;
    const Rigid3d world_from_body(truth.rot.Rotation(tb), truth.pos.Evaluate(tb));
    const Rigid3d cam_from_world = (world_from_body * truth.body_from_cam).Inverse();
    const TimestampNs t_ns = t0 + static_cast<TimestampNs>(std::llround(t_cam * 1e9));
    for (size_t id = 0; id < in.target_points.size(); ++id) {
      Eigen::Vector2d p;
      if (!cam.model.Project(cam_from_world * in.target_points[id], &p)) continue;
      if (p.x() < 0 || p.y() < 0 || p.x() > cam.model.width - 1 || p.y() > cam.model.height - 1) continue;
      cam.t_ns.push_back(t_ns);
      cam.corner_id.push_back(static_cast<int>(id));
      uv.push_back(p + pixel_sigma * Eigen::Vector2d(n01(*rng), n01(*rng)));
    }
  }
  cam.uv.resize(static_cast<Eigen::Index>(uv.size()), 2);
  for (size_t i = 0; i < uv.size(); ++i) cam.uv.row(static_cast<Eigen::Index>(i)) = uv[i].transpose();
  in.cameras.push_back(cam);
  return in;
}

}  // namespace eurocalib::solvers::camera_imu_test
