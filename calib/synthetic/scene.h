// The generator's scenarios and the scene each one builds from the options and the seed: cameras,
// target, trajectory, IMU, tracker (internal to the synthetic module; the truth writers and the
// renderer read a Scene, nothing else).
//
// A scenario is one row of Specs(): which sensors it has, its default duration and the function
// that makes its trajectory. A new scenario is a new row (and, if its motion is new, a new
// trajectory function); everything downstream follows the flags.
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/camera/camera_model.h"
#include "calib/core/constants.h"
#include "calib/core/rigid3d.h"
#include "calib/core/time.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/target_yaml.h"
#include "calib/synthetic/generator.h"
#include "calib/synthetic/trajectory.h"

namespace eurocalib::synthetic {

// First camera timestamp of every sequence: an EuRoC-like epoch (July 2014) in ns.
constexpr TimestampNs kT0Ns = 1404730000000000000LL;

// Stream ids of StreamSeed(seed, id, ...): every random quantity has its own stream, so adding
// one never changes the others.
enum Stream : std::uint64_t {
  kStreamCameras = 1,
  kStreamTrajectory = 2,
  kStreamImuParams = 3,
  kStreamImu = 4,
  kStreamTracker = 5,
  kStreamTrackerNoise = 6,
  kStreamExposure = 7,
  kStreamImage = 100,  // + camera index
};

// EuRoC's imu0 noise densities (ADIS16448, V1_01 mav0/imu0/sensor.yaml): gyro noise, gyro random
// walk, accelerometer noise, accelerometer random walk.
constexpr io::ImuNoise kEurocImuNoise{1.6968e-04, 1.9393e-05, 2.0000e-3, 3.0000e-3};

enum class Tracker { kNone, kVicon, kLeica };

struct Scene;
using TrajectoryMaker = SinusoidTrajectory (*)(const Scene& scene, std::uint64_t seed);

struct ScenarioSpec {
  std::string name;
  bool has_target;
  bool checkerboard;
  bool has_imu;
  Tracker tracker;
  double default_duration_s;
  bool excitation;             // fast rotations and accelerations for camera-IMU calibration
  TrajectoryMaker trajectory;  // called once cameras and target are set
};

const std::vector<ScenarioSpec>& Specs();
const ScenarioSpec& FindSpec(const std::string& name);  // throws std::invalid_argument

struct CameraSetup {
  CameraModel model;
  Rigid3d body_from_camera;
  double exposure_base_s;    // auto-exposure mean
  double exposure_ae_amp;    // relative amplitude of the auto-exposure drift
  double exposure_ae_omega;  // rad/s
  double exposure_ae_phase;
  double gain;  // relative analogue gain
  double Exposure(double t) const {
    return exposure_base_s * (1.0 + exposure_ae_amp * std::sin(exposure_ae_omega * t + exposure_ae_phase));
  }
};

struct TrackerSetup {
  Tracker kind = Tracker::kNone;
  std::string name;
  double rate_hz = 0.0;
  Rigid3d world_from_tracker;
  Rigid3d body_from_sensor;   // marker frame (vicon) or prism (leica, rotation identity)
  double offset_mid_s = 0.0;  // t_body = t_sensor + offset_mid + drift (t_sensor - t_mid_sensor)
  double drift = 0.0;         // s/s
  double jitter_s = 0.0;      // timestamp jitter sigma
  double position_noise_m = 0.0;
  double rotation_noise_rad = 0.0;
};

struct Scene {
  const ScenarioSpec* spec = nullptr;
  double duration_s = 0.0;
  io::TargetConfig target;
  Rigid3d world_from_target;
  SinusoidTrajectory trajectory;  // world_from_body, trajectory time = (t_body - kT0Ns) s
  std::vector<CameraSetup> cameras;
  double camera_offset_s = 0.0;    // t_body = t_cam + camera_offset_s
  io::ImuNoise imu_noise_nominal;  // EuRoC imu0; what the dataset's sensor.yaml states
  io::ImuNoise imu_noise_used;     // zero when ideal
  Eigen::Vector3d gyro_bias0 = Eigen::Vector3d::Zero(), accel_bias0 = Eigen::Vector3d::Zero();
  Eigen::Vector3d gravity_world = Eigen::Vector3d(0, 0, -kDefaultGravityMagnitude);  // m/s^2, z up
  TrackerSetup tracker;

  // End of the sequence on the body clock: t0 + duration.
  TimestampNs EndNs() const { return kT0Ns + static_cast<TimestampNs>(std::llround(duration_s * 1e9)); }
  // Pose of camera `cam` in the target frame at body time t (s of trajectory time).
  Rigid3d TargetFromCamera(int cam, double t_body_s) const {
    return world_from_target.Inverse() * trajectory.Pose(t_body_s) * cameras[cam].body_from_camera;
  }
};

// Throws std::invalid_argument on options the scenario cannot honour.
Scene MakeScene(const SynthOptions& options);

}  // namespace eurocalib::synthetic
