#include "calib/io/target_yaml.h"

#include <algorithm>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "calib/io/dataset.h"
#include "calib/io/yaml_util.h"

namespace eurocalib::io {

using internal::FormatDouble;
using internal::LineOf;

int TargetConfig::PointCols() const { return type == Type::kAprilGrid ? 2 * tag_cols : target_cols; }

int TargetConfig::NumPoints() const {
  return type == Type::kAprilGrid ? 4 * tag_cols * tag_rows : target_cols * target_rows;
}

Eigen::Vector3d TargetConfig::Point(int id) const {
  if (id < 0 || id >= NumPoints()) throw std::out_of_range("target point id " + std::to_string(id));
  const int cols = PointCols();
  const int r = id / cols;
  const int c = id % cols;
  if (type == Type::kAprilGrid) {
    const double pitch = (1.0 + tag_spacing) * tag_size;
    return Eigen::Vector3d((c / 2) * pitch + (c % 2) * tag_size, (r / 2) * pitch + (r % 2) * tag_size, 0.0);
  }
  return Eigen::Vector3d(c * col_spacing_m, r * row_spacing_m, 0.0);
}

std::vector<Eigen::Vector3d> TargetConfig::Points() const {
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(NumPoints());
  for (int i = 0; i < NumPoints(); ++i) pts.push_back(Point(i));
  return pts;
}

std::array<int, 4> TargetConfig::TagCornerIds(int tag_id) const {
  if (type != Type::kAprilGrid || tag_id < 0 || tag_id >= NumTags()) {
    throw std::out_of_range("tag id " + std::to_string(tag_id));
  }
  const int C = 2 * tag_cols;
  const int b = (tag_id / tag_cols) * 2 * C + (tag_id % tag_cols) * 2;
  return {b, b + 1, b + C + 1, b + C};
}

TargetConfig TargetConfig::AprilGrid(int tag_cols, int tag_rows, double tag_size, double tag_spacing) {
  TargetConfig t;
  t.type = Type::kAprilGrid;
  t.tag_cols = tag_cols;
  t.tag_rows = tag_rows;
  t.tag_size = tag_size;
  t.tag_spacing = tag_spacing;
  return t;
}

TargetConfig TargetConfig::Checkerboard(int target_cols, int target_rows, double row_spacing_m,
                                        double col_spacing_m) {
  TargetConfig t;
  t.type = Type::kCheckerboard;
  t.target_cols = target_cols;
  t.target_rows = target_rows;
  t.row_spacing_m = row_spacing_m;
  t.col_spacing_m = col_spacing_m;
  return t;
}

void TargetConfig::Check() const {
  if (type == Type::kAprilGrid) {
    if (tag_cols < 1 || tag_rows < 1)
      throw std::invalid_argument("aprilgrid: tagCols and tagRows must be >= 1");
    if (!(tag_size > 0)) throw std::invalid_argument("aprilgrid: tagSize must be > 0 (metres)");
    if (!(tag_spacing > 0)) throw std::invalid_argument("aprilgrid: tagSpacing must be > 0 (gap / tagSize)");
  } else {
    if (target_cols < 2 || target_rows < 2) {
      throw std::invalid_argument("checkerboard: targetCols and targetRows must be >= 2 inner corners");
    }
    if (!(row_spacing_m > 0) || !(col_spacing_m > 0)) {
      throw std::invalid_argument("checkerboard: rowSpacingMeters and colSpacingMeters must be > 0");
    }
  }
}

TargetConfig ParseTargetYaml(const std::string& text, const std::string& path) {
  const YAML::Node root = internal::LoadYaml(text, path);
  internal::YamlReader r(path, nullptr);
  if (!root.IsMap()) r.Fail(0, "file is not a YAML mapping", "a Kalibr target file (target_type: ...)");
  TargetConfig t;
  const char* type_key = root["target_type"] ? "target_type" : "targetType";
  if (!root[type_key]) {
    r.Fail(0, "missing target_type", "target_type: 'aprilgrid' or 'checkerboard'");
  }
  std::string type;
  r.String(root, type_key, &type);
  // Kalibr keys, with the old names as alternatives.
  auto get_int = [&](const char* key, const char* old_key, int* out) {
    const char* k = root[key] ? key : old_key;
    if (!k || !root[k]) r.Fail(0, std::string("missing ") + key, std::string(key) + ": an integer");
    r.Int(root, k, out);
  };
  auto get_double = [&](const char* key, const char* old_key, double* out) {
    const char* k = root[key] ? key : old_key;
    if (!k || !root[k]) r.Fail(0, std::string("missing ") + key, std::string(key) + ": a number");
    r.Double(root, k, out);
  };
  // A length in metres that no printed target has: millimetres given as metres (88 for 0.088)
  // or a size below a millimetre. Named at reading, with its line, before any solve scales the
  // world by it.
  auto check_length = [&](const char* key, const char* old_key, double v) {
    constexpr double kMin = 1e-3, kMax = 10.0;
    if (v >= kMin && v <= kMax) return;
    const char* k = root[key] ? key : old_key;
    std::ostringstream what;
    what << key << " " << v << " m is not a plausible target size"
         << (v > kMax ? " (millimetres given as metres?)" : "");
    r.Fail(LineOf(root[k]), what.str(), std::string(key) + " in metres, between 0.001 and 10");
  };
  if (type == "aprilgrid") {
    t.type = TargetConfig::Type::kAprilGrid;
    get_int("tagCols", nullptr, &t.tag_cols);
    get_int("tagRows", nullptr, &t.tag_rows);
    get_double("tagSize", nullptr, &t.tag_size);
    get_double("tagSpacing", nullptr, &t.tag_spacing);
    if (t.tag_size > 0) check_length("tagSize", nullptr, t.tag_size);
  } else if (type == "checkerboard") {
    t.type = TargetConfig::Type::kCheckerboard;
    get_int("targetCols", nullptr, &t.target_cols);
    get_int("targetRows", nullptr, &t.target_rows);
    get_double("rowSpacingMeters", "rowsMetricSize", &t.row_spacing_m);
    get_double("colSpacingMeters", "colsMetricSize", &t.col_spacing_m);
    if (t.row_spacing_m > 0) check_length("rowSpacingMeters", "rowsMetricSize", t.row_spacing_m);
    if (t.col_spacing_m > 0) check_length("colSpacingMeters", "colsMetricSize", t.col_spacing_m);
  } else {
    r.Fail(LineOf(root[type_key]), "unknown target_type '" + type + "'", "'aprilgrid' or 'checkerboard'");
  }
  try {
    t.Check();
  } catch (const std::invalid_argument& e) {
    r.Fail(0, e.what(), "a valid target geometry");
  }
  return t;
}

TargetConfig ReadTargetYaml(const std::string& path) {
  return ParseTargetYaml(internal::ReadTextFile(path), path);
}

std::string FormatTargetYaml(const TargetConfig& t) {
  // One row per key, as Kalibr's own target files lay them out: key, value, comment.
  struct Row {
    const char* key;
    std::string value;
    const char* comment;
  };
  const bool april = t.type == TargetConfig::Type::kAprilGrid;
  const std::vector<Row> rows =
      april ? std::vector<Row>{{"target_type", "'aprilgrid'", "gridtype"},
                               {"tagCols", std::to_string(t.tag_cols), "number of apriltags"},
                               {"tagRows", std::to_string(t.tag_rows), "number of apriltags"},
                               {"tagSize", FormatDouble(t.tag_size), "size of apriltag, edge to edge [m]"},
                               {"tagSpacing", FormatDouble(t.tag_spacing),
                                "ratio of space between tags to tagSize"}}
            : std::vector<Row>{
                  {"target_type", "'checkerboard'", "gridtype"},
                  {"targetCols", std::to_string(t.target_cols), "number of internal chessboard corners"},
                  {"targetRows", std::to_string(t.target_rows), "number of internal chessboard corners"},
                  {"rowSpacingMeters", FormatDouble(t.row_spacing_m), "size of one chessboard square [m]"},
                  {"colSpacingMeters", FormatDouble(t.col_spacing_m), "size of one chessboard square [m]"}};
  std::string out;
  for (const Row& r : rows) {
    std::string line = std::string(r.key) + ": " + r.value;
    line.resize(std::max<size_t>(line.size() + 1, 30), ' ');
    out += line + "#" + r.comment + "\n";
  }
  return out;
}

void WriteTargetYaml(const std::string& path, const TargetConfig& target) {
  WriteFileAtomic(path, FormatTargetYaml(target));
}

}  // namespace eurocalib::io
