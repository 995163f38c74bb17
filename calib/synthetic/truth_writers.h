// The files `eurocalib synth` writes besides the images, one writer per sensor (internal to the
// synthetic module; layout in data_specs/synth.md, truth.yaml in data_specs/truth_yaml.md).
// Each writes atomically through calib/io.
#pragma once

#include <filesystem>
#include <vector>

#include "calib/core/time.h"
#include "calib/io/sensor_yaml.h"
#include "calib/synthetic/generator.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/scene.h"

namespace eurocalib::synthetic {

// Where one sequence goes: OUT/mav0 (the recording) and OUT/truth/mav0 (the truth per sensor).
struct OutputLayout {
  std::filesystem::path out, mav0, truth;
};

// The stamps of the streams, for truth.yaml.
struct StreamStamps {
  int num_imu = 0;
  TimestampNs imu_t0_ns = 0;
  std::vector<TimestampNs> camera_t_ns;  // camera clock, mid-exposure
  int num_tracker = 0;
  TimestampNs tracker_t0_ns = 0;   // first tracker stamp before jitter (tracker clock)
  TimestampNs tracker_mid_ns = 0;  // the drift's reference (tracker clock)
};

// truth/mav0/state_groundtruth_estimate0/{data.csv, sensor.yaml}: the body pose, velocity and
// biases at every IMU stamp, in the tracker frame when there is a tracker, else in the world.
void WriteGroundTruth(const OutputLayout& dirs, const Scene& scene, const ImuSimulation& imu);

// mav0/imu0/{sensor.yaml, data.csv} and truth/mav0/imu0/sensor.yaml.
void WriteImu(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
              const ImuSimulation& imu);

// mav0/<tracker>/{sensor.yaml, data.csv} on the tracker clock and truth/mav0/<tracker>/sensor.yaml;
// fills the tracker fields of `stamps`.
void WriteTracker(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
                  StreamStamps* stamps);

// What cam0 sees: corners of the noise-free projections and frames with any.
struct CameraCoverage {
  long cam0_corners = 0;
  long cam0_frames_seen = 0;
};
// truth/mav0/camN/{sensor.yaml, target_from_camera.csv, corners.csv} for every camera.
CameraCoverage WriteCameraTruth(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
                                const std::vector<TimestampNs>& camera_t_ns);

// truth/truth.yaml.
void WriteTruthYaml(const OutputLayout& dirs, const SynthOptions& options, const Scene& scene,
                    const StreamStamps& stamps, const ImuSimulation* imu);

// A camera's sensor.yaml: the truth (intrinsics, T_BS, offset) or the uncalibrated placeholder
// the recording holds.
io::SensorYaml CameraYaml(const CameraSetup& camera, double rate_hz, bool truth, double offset_s, int index);

}  // namespace eurocalib::synthetic
