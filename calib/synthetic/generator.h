// `eurocalib synth`: synthetic ASL/EuRoC sequences with exact truth (data_specs/synth.md).
//
// Writes OUT/mav0/<sensor>/... (what a recording would contain), OUT/target.yaml, and the truth
// beside it: OUT/truth/mav0/<sensor>/sensor.yaml in the format the calibration commands write,
// OUT/truth/mav0/state_groundtruth_estimate0 (body trajectory at the IMU rate), per camera the
// true target_from_camera poses and the noise-free corner projections, and OUT/truth/truth.yaml
// (data_specs/truth_yaml.md). Deterministic in the seed, whatever the thread count.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "calib/core/constants.h"
#include "calib/synthetic/renderer.h"

namespace eurocalib::synthetic {

// The scenario names are part of the interface.
const std::vector<std::string>& ScenarioNames();

struct SynthOptions {
  std::string output;                  // OUT folder (created)
  std::string scenario = "cam_april";  // one of ScenarioNames()
  std::uint64_t seed = 0;
  double duration_s = 0.0;  // s; <= 0: the scenario's default
  int num_cameras = -1;     // < 0: the scenario's default (2, or 0 without a target)
  // t_body = t_sensor + offset: camera-IMU for imu_april (default 0.004 s), tracker-IMU for
  // vicon_room / machine_hall (default 0.2 s, |offset| <= 0.5 s). Cameras of cam_april and
  // cam_checkerboard have offset 0 (there is no IMU clock to differ from).
  std::optional<double> time_offset_s;
  bool write_images = true;  // false: no camera folders under mav0 (truth still written)
  bool ideal = false;        // no image/IMU/tracker noise, no biases, jitter or drift
  bool motion_blur = true;   // integrate the motion over the exposure
  int num_threads = 0;       // 0: hardware concurrency; the output does not depend on it
  double camera_rate_hz = 20.0;
  double imu_rate_hz = 200.0;
  // Local gravity of the simulated world (m/s^2; truth.yaml gravity_world). Solvers assume
  // kDefaultGravityMagnitude unless told otherwise, so another value tests their sensitivity.
  double gravity_magnitude = kDefaultGravityMagnitude;
  // Time-correlated IMU errors that the written noise model (sensor.yaml) does not state: per
  // axis a first-order Gauss-Markov process (imu_simulator.h, BiasInstability) whose stationary
  // sigma is imu_correlated_error_sigma times that axis' discrete white-noise sigma
  // (density / sqrt(dt)), correlation time imu_correlated_error_time_s. 0: off.
  double imu_correlated_error_sigma = 0.0;
  double imu_correlated_error_time_s = 0.03;
  RenderOptions render;  // image formation (noise is off when ideal)
  void Check() const;    // throws std::invalid_argument
};

struct SynthSummary {
  std::string scenario;
  double duration_s = 0.0;
  int num_cameras = 0;
  int frames_per_camera = 0;
  int imu_samples = 0;
  int tracker_samples = 0;
  double mean_corners_per_frame = 0.0;  // noise-free projections inside the image, cam0
  double frames_with_target = 0.0;      // fraction of cam0 frames with at least one tag/board seen
  double seconds = 0.0;                 // wall time
};

// Rewriting a sequence of ours replaces it whole (stale frames of a longer run would otherwise
// remain): an OUT whose truth/truth.yaml says "generator: eurocalib synth" loses its mav0/, truth/,
// target.yaml and preview.png; anything else in OUT is left alone, and a mav0/ we did not write is
// refused (std::invalid_argument). Every scenario's writer calls it first.
void PrepareOutputFolder(const std::string& output);

// progress(done, total) is called from the calling thread while frames render; returning false
// aborts (files already written stay, the truth is written first).
SynthSummary Generate(const SynthOptions& options, const std::function<bool(int, int)>& progress = nullptr);

}  // namespace eurocalib::synthetic
