// Plane-to-image homographies: the target detectors' and the calibration's initial poses.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace eurocalib {

// H (H(2,2) = 1) with image ~ H [board, 1]^T, minimising the sum of squared image distances
// sum_i |pi(H [b_i, 1]) - m_i|^2 [px^2]: the estimate cv::findHomography(board, image, 0) makes
// (normalised linear start, then a nonlinear least-squares refinement when there are more than
// four points), without its per-call allocations. With four points the homography through them
// exactly. False when the points are too few (< 4), degenerate (all on a line along an axis) or
// the solve fails.
bool FitHomography(const std::vector<Eigen::Vector2d>& board, const std::vector<Eigen::Vector2d>& image,
                   Eigen::Matrix3d* H);

// pi(H [x, y, 1]^T).
inline Eigen::Vector2d ApplyHomography(const Eigen::Matrix3d& H, double x, double y) {
  const Eigen::Vector3d p = H * Eigen::Vector3d(x, y, 1.0);
  return p.head<2>() / p.z();
}

}  // namespace eurocalib
