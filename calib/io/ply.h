// data.ply of a pointcloud sensor: ASCII PLY with a vertex element (data_specs/ply.md).
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/io/errors.h"

namespace eurocalib::io {

struct PointCloud {
  std::vector<std::string> property_names;  // vertex properties in file order; x, y, z first
  Eigen::MatrixXd vertices;                 // num_vertices x property_names.size()
  std::vector<std::string> comments;        // "comment ..." header lines, kept for round trips
};
PointCloud ReadPly(const std::string& path);
void WritePly(const std::string& path, const PointCloud& cloud);  // ASCII, atomic

}  // namespace eurocalib::io
