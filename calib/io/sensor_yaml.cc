#include "calib/io/sensor_yaml.h"

#include <algorithm>
#include <set>

#include <Eigen/SVD>

#include "calib/io/dataset.h"
#include "calib/io/yaml_util.h"

namespace eurocalib::io {
namespace {

using internal::FormatDouble;
using internal::FormatDoubleList;
using internal::LineOf;
using internal::YamlReader;

// Keys with a typed field; everything else goes to `extra`.
const std::set<std::string>& TypedKeys() {
  static const std::set<std::string> keys = {"sensor_type",
                                             "comment",
                                             "T_BS",
                                             "rate_hz",
                                             "resolution",
                                             "camera_model",
                                             "intrinsics",
                                             "distortion_model",
                                             "distortion_coefficients",
                                             "gyroscope_noise_density",
                                             "gyroscope_random_walk",
                                             "accelerometer_noise_density",
                                             "accelerometer_random_walk",
                                             "time_offset_s"};
  return keys;
}

constexpr double kRotationTolerance = 1e-3;  // |R^T R - I|: files print 5 to 12 digits

void ParseTBS(const YamlReader& r, const YAML::Node& root, SensorYaml* s) {
  const YAML::Node t = root["T_BS"];
  const int line = LineOf(t);
  if (!t.IsMap()) {
    r.Fail(line, "T_BS is not a mapping", "T_BS: {cols: 4, rows: 4, data: [16 numbers]}");
    return;
  }
  int rows = 0, cols = 0;
  if (!t["rows"] || !t["cols"] || !t["data"]) {
    r.Fail(line, "T_BS lacks rows, cols or data", "T_BS: {cols: 4, rows: 4, data: [16 numbers]}");
    return;
  }
  if (!r.Int(t, "rows", &rows) || !r.Int(t, "cols", &cols)) return;
  if (rows != 4 || cols != 4) {
    r.Fail(line, "T_BS is " + std::to_string(rows) + "x" + std::to_string(cols), "a 4x4 matrix");
    return;
  }
  std::vector<double> data;
  if (!r.DoubleList(t, "data", &data, 16)) return;
  Eigen::Matrix4d m;
  for (int i = 0; i < 16; ++i) m(i / 4, i % 4) = data[i];  // row-major in the file
  s->T_BS = m;
  const Eigen::Matrix3d R = m.topLeftCorner<3, 3>();
  const double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  const bool last_row_ok = (m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() < 1e-9;
  if (orth > kRotationTolerance || R.determinant() < 0 || !last_row_ok) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "T_BS is not a rigid transform (|R'R - I| = %.2g, det R = %.4g%s)", orth,
                  R.determinant(), last_row_ok ? "" : ", last row not [0 0 0 1]");
    r.Fail(LineOf(t["data"]), buf, "a rotation (orthonormal, det +1) and last row [0, 0, 0, 1]");
    return;
  }
}

SensorYaml ParseRoot(const YAML::Node& root, const std::string& path, IssueSink* sink) {
  YamlReader r(path, sink);
  SensorYaml s;
  if (!root.IsMap()) {
    r.Fail(root.IsDefined() ? LineOf(root) : 0, "file is not a YAML mapping",
           "key: value lines starting with sensor_type");
    return s;
  }
  if (!root["sensor_type"]) {
    r.Fail(0, "missing sensor_type", "one of imu, camera, position, pose, pointcloud, visual-inertial");
  } else if (r.String(root, "sensor_type", &s.sensor_type)) {
    const auto& known = KnownSensorTypes();
    if (std::find(known.begin(), known.end(), s.sensor_type) == known.end()) {
      r.Fail(LineOf(root["sensor_type"]), "unknown sensor_type '" + s.sensor_type + "'",
             "one of imu, camera, position, pose, pointcloud, visual-inertial");
    }
  }
  if (root["comment"]) {
    if (root["comment"].IsScalar()) {
      s.comment = root["comment"].Scalar();
    } else if (!root["comment"].IsNull()) {
      r.Fail(LineOf(root["comment"]), "comment is not a string", "a string");
    }
  }
  if (root["T_BS"]) {
    ParseTBS(r, root, &s);
  } else {
    r.Fail(0, "missing T_BS", "T_BS: {cols: 4, rows: 4, data: [16 numbers]} (sensor to body)");
  }
  double v = 0;
  if (root["rate_hz"] && r.Double(root, "rate_hz", &v)) {
    if (v <= 0) {
      r.Fail(LineOf(root["rate_hz"]), "rate_hz is " + FormatDouble(v), "a positive rate in Hz");
    } else {
      s.rate_hz = v;
    }
  }
  if (root["resolution"]) {
    std::vector<double> res;
    if (r.DoubleList(root, "resolution", &res, 2)) {
      if (res[0] < 1 || res[1] < 1 || res[0] != std::floor(res[0]) || res[1] != std::floor(res[1])) {
        r.Fail(LineOf(root["resolution"]), "resolution is not two positive integers",
               "[width, height] in pixels");
      } else {
        s.resolution = std::array<int, 2>{static_cast<int>(res[0]), static_cast<int>(res[1])};
      }
    }
  }
  if (root["camera_model"]) r.String(root, "camera_model", &s.camera_model);
  if (root["intrinsics"]) r.DoubleList(root, "intrinsics", &s.intrinsics, 4);
  if (root["distortion_model"]) r.String(root, "distortion_model", &s.distortion_model);
  if (root["distortion_coefficients"]) {
    r.DoubleList(root, "distortion_coefficients", &s.distortion_coefficients);
  }
  const char* noise_keys[] = {"gyroscope_noise_density", "gyroscope_random_walk",
                              "accelerometer_noise_density", "accelerometer_random_walk"};
  int present = 0;
  for (const char* k : noise_keys) present += root[k] ? 1 : 0;
  if (present > 0) {
    ImuNoise n;
    double* fields[] = {&n.gyroscope_noise_density, &n.gyroscope_random_walk, &n.accelerometer_noise_density,
                        &n.accelerometer_random_walk};
    bool ok = true;
    for (int i = 0; i < 4; ++i) {
      if (!root[noise_keys[i]]) {
        r.Fail(0, std::string("missing ") + noise_keys[i], "all four IMU noise densities");
        ok = false;
      } else if (!r.Double(root, noise_keys[i], fields[i])) {
        ok = false;
      } else if (*fields[i] < 0) {
        r.Fail(LineOf(root[noise_keys[i]]), std::string(noise_keys[i]) + " is negative",
               "a non-negative noise density");
        ok = false;
      }
    }
    if (ok) s.imu_noise = n;
  }
  if (root["time_offset_s"] && r.Double(root, "time_offset_s", &v)) s.time_offset_s = v;

  for (const auto& kv : root) {
    const std::string key = kv.first.Scalar();
    if (TypedKeys().count(key)) continue;
    YAML::Emitter e;
    e.SetMapFormat(YAML::Flow);
    e.SetSeqFormat(YAML::Flow);
    e.SetDoublePrecision(17);
    e << kv.second;
    s.extra.emplace_back(key, e.c_str());
  }
  return s;
}

// "data: [a, b, c, d,\n         e, ...]" in the shipped 4-per-line layout.
std::string FormatTBS(const Eigen::Matrix4d& m) {
  std::string s = "T_BS:\n  cols: 4\n  rows: 4\n  data: [";
  for (int i = 0; i < 4; ++i) {
    if (i) s += "         ";
    for (int j = 0; j < 4; ++j) {
      s += FormatDouble(m(i, j));
      s += (i == 3 && j == 3) ? "]\n" : (j == 3 ? ",\n" : ", ");
    }
  }
  return s;
}

std::string FormatString(const std::string& v) {
  YAML::Emitter e;
  e << v;
  return e.c_str();
}

}  // namespace

const std::vector<std::string>& KnownSensorTypes() {
  static const std::vector<std::string> types = {"imu",  "camera",     "position",
                                                 "pose", "pointcloud", "visual-inertial"};
  return types;
}

Rigid3d SensorYaml::body_from_sensor() const {
  return Rigid3d(Eigen::Quaterniond(NearestRotation(T_BS.topLeftCorner<3, 3>())),
                 T_BS.topRightCorner<3, 1>());
}

Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

SensorYaml ParseSensorYaml(const std::string& text, const std::string& path, IssueSink* sink) {
  return ParseRoot(internal::LoadYaml(text, path), path, sink);
}

SensorYaml ReadSensorYaml(const std::string& path, IssueSink* sink) {
  return ParseSensorYaml(internal::ReadTextFile(path), path, sink);
}

std::string FormatSensorYaml(const SensorYaml& s) {
  std::string out;
  const bool is_imu = s.sensor_type == "imu";
  out += is_imu ? "#Default imu sensor yaml file\n" : "# General sensor definitions.\n";
  out += "sensor_type: " + s.sensor_type + "\n";
  out += "comment: " + FormatString(s.comment) + "\n\n";
  out += "# Sensor extrinsics wrt. the body-frame.\n";
  out += FormatTBS(s.T_BS);
  const bool camera_block = s.resolution || !s.intrinsics.empty() || !s.camera_model.empty();
  if (camera_block) out += "\n# Camera specific definitions.\n";
  if (s.rate_hz) out += "rate_hz: " + FormatDouble(*s.rate_hz) + "\n";
  if (s.resolution) {
    out += "resolution: [" + std::to_string((*s.resolution)[0]) + ", " + std::to_string((*s.resolution)[1]) +
           "]\n";
  }
  if (!s.camera_model.empty()) out += "camera_model: " + s.camera_model + "\n";
  if (!s.intrinsics.empty()) out += "intrinsics: " + FormatDoubleList(s.intrinsics) + " #fu, fv, cu, cv\n";
  if (!s.distortion_model.empty()) out += "distortion_model: " + s.distortion_model + "\n";
  if (!s.distortion_coefficients.empty()) {
    out += "distortion_coefficients: " + FormatDoubleList(s.distortion_coefficients) + "\n";
  }
  if (s.imu_noise) {
    const ImuNoise& n = *s.imu_noise;
    out += "\n# inertial sensor noise model parameters (static)\n";
    out += "gyroscope_noise_density: " + FormatDouble(n.gyroscope_noise_density) +
           "     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )\n";
    out += "gyroscope_random_walk: " + FormatDouble(n.gyroscope_random_walk) +
           "       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\n";
    out += "accelerometer_noise_density: " + FormatDouble(n.accelerometer_noise_density) +
           "  # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )\n";
    out += "accelerometer_random_walk: " + FormatDouble(n.accelerometer_random_walk) +
           "    # [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )\n";
  }
  if (s.time_offset_s || !s.extra.empty()) out += "\n# eurocalib additions (data_specs/sensor_yaml.md).\n";
  if (s.time_offset_s) {
    out += "time_offset_s: " + FormatDouble(*s.time_offset_s) + "  # t_body = t_sensor + time_offset_s\n";
  }
  for (const auto& kv : s.extra) out += kv.first + ": " + kv.second + "\n";
  return out;
}

void WriteSensorYaml(const std::string& path, const SensorYaml& sensor) {
  WriteFileAtomic(path, FormatSensorYaml(sensor));
}

}  // namespace eurocalib::io
