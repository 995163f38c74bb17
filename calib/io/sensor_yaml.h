// sensor.yaml and body.yaml of an ASL/EuRoC dataset (data_specs/sensor_yaml.md).
#pragma once

#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "calib/core/rigid3d.h"
#include "calib/io/errors.h"

namespace eurocalib::io {

// Continuous-time IMU noise densities exactly as sensor.yaml states them.
struct ImuNoise {
  double gyroscope_noise_density = 0.0;      // rad / s / sqrt(Hz)
  double gyroscope_random_walk = 0.0;        // rad / s^2 / sqrt(Hz)
  double accelerometer_noise_density = 0.0;  // m / s^2 / sqrt(Hz)
  double accelerometer_random_walk = 0.0;    // m / s^3 / sqrt(Hz)
};

// One sensor.yaml. Keys the shipped files use are typed fields; any other key is kept verbatim
// in `extra` (in file order, value as YAML flow text) so that read -> write keeps everything.
struct SensorYaml {
  std::string sensor_type;  // imu | camera | position | pose | pointcloud | visual-inertial
  std::string comment;
  // T_BS, row-major 4x4 exactly as in the file (shipped files print as few as 5 digits, so the
  // matrix is kept as written for lossless round trips): x_in_body = T_BS * x_in_sensor.
  Eigen::Matrix4d T_BS = Eigen::Matrix4d::Identity();
  // T_BS with its rotation projected onto SO(3); the form solvers use.
  Rigid3d body_from_sensor() const;
  void set_body_from_sensor(const Rigid3d& body_from_sensor) { T_BS = body_from_sensor.ToMatrix(); }
  std::optional<double> rate_hz;

  // camera
  std::optional<std::array<int, 2>> resolution;  // [width, height] px
  std::string camera_model;                      // pinhole
  std::vector<double> intrinsics;                // [fu, fv, cu, cv] px
  std::string distortion_model;                  // radial-tangential | equidistant
  std::vector<double> distortion_coefficients;   // radtan [k1, k2, p1, p2]; equi [k1..k4]

  // imu
  std::optional<ImuNoise> imu_noise;

  // ours (data_specs/conventions.md): t_body = t_sensor + time_offset_s
  std::optional<double> time_offset_s;

  std::vector<std::pair<std::string, std::string>> extra;  // other keys, YAML flow text
};

// Reads a sensor.yaml, tolerating the real files' quirks (OpenCV "%YAML:1.0" line, CRLF,
// comments after values, indented top-level keys). Throws FormatError naming file and line.
// With `sink`, every problem is reported there and parsing goes on (for the validator).
SensorYaml ReadSensorYaml(const std::string& path, IssueSink* sink = nullptr);
SensorYaml ParseSensorYaml(const std::string& text, const std::string& path_for_messages,
                           IssueSink* sink = nullptr);

// The sensor types of the paper.
const std::vector<std::string>& KnownSensorTypes();

// Projects a near-rotation (e.g. printed with 5 digits) onto SO(3) by SVD.
Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m);

// Writes in the shipped layout (same keys, order and comments), full double precision, extra
// keys after the shipped ones. Atomic: temp file in the same folder, then rename.
void WriteSensorYaml(const std::string& path, const SensorYaml& sensor);
std::string FormatSensorYaml(const SensorYaml& sensor);

}  // namespace eurocalib::io
