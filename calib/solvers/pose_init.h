// Pose of a planar target from one frame's corners, for a camera with known intrinsics: the one
// target-pose estimator of every solver (camera calibration, camera-IMU) and of compare (through
// _core.estimate_planar_target_pose).
//
// Method: each corner is unprojected to a normalised ray (the distortion is removed exactly by
// CameraModel::Unproject), the planar PnP problem on those rays is solved by IPPE (OpenCV's
// SOLVEPNP_IPPE, which returns the pose of a plane z = 0 from a homography, without a guess),
// and the pose is refined on the pixel reprojection error by Gauss-Newton steps until a step is
// below 1e-12 (rad, m): the pose is the least-squares optimum to rounding, where the gradient
// vanishes. Only when Gauss-Newton from IPPE's pose does not get there (a step raises the cost
// far from the optimum) does Levenberg-Marquardt (Ceres) run first, and Gauss-Newton after it.
//
// Information: with the pose written as Exp(d) R^, t^ + dt (d a rotation vector in the camera
// frame, the left perturbation of calib/core/manifolds.h) and J the Jacobian of the 2n pixel
// residuals in e = [d; dt] at the estimate,
//   information = J^T J / sigma^2,   sigma = options.pixel_sigma_px,
// so that sum_k |r_k|^2 / sigma^2 = c + e^T information e to second order in e, and its inverse
// is the pose covariance for corners with independent noise of sigma px per axis.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "calib/camera/camera_model.h"
#include "calib/core/rigid3d.h"

namespace eurocalib::solvers {

struct PlanarPoseOptions {
  int min_points = 4;           // corners needed (a homography has 8 degrees of freedom)
  double max_rms_px = 10.0;     // a refined pose with a larger RMS is refused
  bool refine = true;           // refinement on pixel residuals after IPPE
  double pixel_sigma_px = 1.0;  // corner noise per axis that scales `information`, px
  void Check() const;           // throws std::invalid_argument
};

struct PlanarPose {
  Rigid3d cam_from_target;
  double rms_px = 0.0;    // RMS of the pixel residual norms over the points used
  int num_points = 0;     // points that unprojected and were used
  std::vector<int> used;  // their indices into the input
  // J^T J / sigma^2 in [rotation (left, camera frame, rad), translation (m)] (see above).
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Zero();
};

// points_in_target must lie on the plane z = 0 of the target frame (both target kinds do).
// Returns nothing when fewer than min_points corners unproject, the points are collinear,
// the target would be behind the camera, or the RMS exceeds max_rms_px.
std::optional<PlanarPose> EstimatePlanarTargetPose(const CameraModel& camera,
                                                   const std::vector<Eigen::Vector2d>& uv,
                                                   const std::vector<Eigen::Vector3d>& points_in_target,
                                                   const PlanarPoseOptions& options = PlanarPoseOptions());

// Homography H (3x3, H(2,2) = 1) with uv ~ H [X, Y, 1]^T from points on the target plane z = 0
// (FitHomography, calib/core/homography.h: the estimate cv::findHomography makes, no RANSAC).
// Returns nothing for fewer than 4 points or a degenerate configuration.
std::optional<Eigen::Matrix3d> EstimateTargetHomography(const std::vector<Eigen::Vector2d>& uv,
                                                        const std::vector<Eigen::Vector3d>& points_in_target);

}  // namespace eurocalib::solvers
