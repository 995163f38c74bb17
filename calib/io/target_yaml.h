// Kalibr target files: aprilgrid and checkerboard, including the old key names
// (data_specs/target_yaml.md). The geometry follows Kalibr exactly (field notes):
//
// AprilGrid: a (2*tagRows) x (2*tagCols) lattice of tag corners. Point id = r * (2*tagCols) + c
// sits at x = floor(c/2)*(1+spacing)*size + (c%2)*size, y likewise with r, z = 0; origin at the
// outer bottom-left corner of tag 0, x right, y up, z out of the board. Tag k (row k / tagCols,
// column k % tagCols from the bottom-left) owns ids [b, b+1, b+C+1, b+C] with C = 2*tagCols,
// b = (k / tagCols)*2*C + (k % tagCols)*2: bottom-left, bottom-right, top-right, top-left.
//
// Checkerboard with targetRows x targetCols inner corners: id = r * targetCols + c at
// (c * colSpacingMeters, r * rowSpacingMeters, 0).
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/io/errors.h"

namespace eurocalib::io {

struct TargetConfig {
  enum class Type { kAprilGrid, kCheckerboard };
  Type type = Type::kAprilGrid;

  // aprilgrid
  int tag_cols = 0;
  int tag_rows = 0;
  double tag_size = 0.0;     // m, outer edge of the black square
  double tag_spacing = 0.0;  // gap / tag_size
  // checkerboard (inner corners)
  int target_cols = 0;
  int target_rows = 0;
  double row_spacing_m = 0.0;
  double col_spacing_m = 0.0;

  int NumPoints() const;                // grid points (AprilGrid) or inner corners
  int PointCols() const;                // points per lattice row
  Eigen::Vector3d Point(int id) const;  // in the target frame, metres
  std::vector<Eigen::Vector3d> Points() const;
  int NumTags() const { return tag_cols * tag_rows; }
  std::array<int, 4> TagCornerIds(int tag_id) const;  // BL, BR, TR, TL (AprilGrid only)
  void Check() const;                                 // throws std::invalid_argument

  static TargetConfig AprilGrid(int tag_cols, int tag_rows, double tag_size, double tag_spacing);
  static TargetConfig Checkerboard(int target_cols, int target_rows, double row_spacing_m,
                                   double col_spacing_m);
};

TargetConfig ReadTargetYaml(const std::string& path);
TargetConfig ParseTargetYaml(const std::string& text, const std::string& path_for_messages);
std::string FormatTargetYaml(const TargetConfig& target);  // Kalibr's current key names
void WriteTargetYaml(const std::string& path, const TargetConfig& target);

}  // namespace eurocalib::io
