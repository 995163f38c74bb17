#include "calib/solvers/pose_init.h"

#include <cmath>
#include <stdexcept>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include <Eigen/Dense>

#include "calib/camera/reprojection_cost.h"
#include "calib/core/homography.h"
#include "calib/core/so3.h"

namespace eurocalib::solvers {

void PlanarPoseOptions::Check() const {
  if (min_points < 4) throw std::invalid_argument("PlanarPoseOptions.min_points must be >= 4");
  if (!(max_rms_px > 0)) throw std::invalid_argument("PlanarPoseOptions.max_rms_px must be > 0");
  if (!(pixel_sigma_px > 0)) throw std::invalid_argument("PlanarPoseOptions.pixel_sigma_px must be > 0");
}

namespace {

// True when the points span the plane: the smaller singular value of the centred (X, Y)
// cloud is not negligible against the larger one.
bool SpansPlane(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 3) return false;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : points) mean += p.head<2>();
  mean /= static_cast<double>(points.size());
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const auto& p : points) {
    const Eigen::Vector2d d = p.head<2>() - mean;
    scatter += d * d.transpose();
  }
  const Eigen::Vector2d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(scatter).eigenvalues();
  return ev(1) > 0 && ev(0) > 1e-6 * ev(1);
}

// Pixel residuals r (2n) of the points at `pose` and their Jacobian J (2n x 6) in
// e = [d, dt] of the pose Exp(d) R, t + dt: with P = R X + t, dP/dd = -[R X]x and dP/dt = I.
// False when a point is behind the camera.
bool ResidualsAndJacobian(const CameraModel& camera, const Rigid3d& pose,
                          const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector2d>& uv,
                          Eigen::VectorXd* r, Eigen::MatrixXd* J) {
  const Eigen::Index n = static_cast<Eigen::Index>(points.size());
  r->resize(2 * n);
  J->resize(2 * n, 6);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d rotated = pose.rotation * points[i];
    double p[2];
    Eigen::Matrix<double, 2, 3> J_P;
    if (!reprojection_internal::ProjectWithJacobians(camera.type, camera.params.data(),
                                                     rotated + pose.translation, p, nullptr, &J_P)) {
      return false;
    }
    r->segment<2>(2 * i) = Eigen::Vector2d(p[0], p[1]) - uv[i];
    J->block<2, 3>(2 * i, 0) = -J_P * so3::Hat<double>(rotated);
    J->block<2, 3>(2 * i, 3) = J_P;
  }
  return true;
}

// Gauss-Newton from a pose near the optimum until the step is below 1e-12 (at most 10 steps; a
// step that raises the cost ends it). Leaves r and J at the returned pose. *converged (optional):
// whether it ended at the optimum to rounding, i.e. on a step below 1e-12 or on a step below 1e-8
// that raised the cost (Gauss-Newton converges quadratically, so such a step is the distance to
// the optimum and its cost change is rounding); false when it stopped far from it.
Rigid3d Polish(const CameraModel& camera, Rigid3d pose, const std::vector<Eigen::Vector3d>& points,
               const std::vector<Eigen::Vector2d>& uv, Eigen::VectorXd* r, Eigen::MatrixXd* J,
               bool* converged = nullptr) {
  constexpr double kStepDone = 1e-12, kStepRounding = 1e-8;  // rad, m
  bool done = false;
  for (int it = 0; it < 10 && !done; ++it) {
    const Eigen::Matrix<double, 6, 1> step = -(J->transpose() * *J).ldlt().solve(J->transpose() * *r);
    if (!step.allFinite()) break;
    if (step.norm() < kStepDone) {
      done = true;
      break;
    }
    const Rigid3d next(so3::Exp<double>(Eigen::Vector3d(step.head<3>())) * pose.rotation,
                       pose.translation + step.tail<3>());
    Eigen::VectorXd r_next;
    Eigen::MatrixXd J_next;
    if (!ResidualsAndJacobian(camera, next, points, uv, &r_next, &J_next)) break;
    if (r_next.squaredNorm() > r->squaredNorm()) {
      done = step.norm() < kStepRounding;
      break;
    }
    pose = next;
    *r = std::move(r_next);
    *J = std::move(J_next);
  }
  if (converged) *converged = done;
  return pose;
}

}  // namespace

std::optional<PlanarPose> EstimatePlanarTargetPose(const CameraModel& camera,
                                                   const std::vector<Eigen::Vector2d>& uv,
                                                   const std::vector<Eigen::Vector3d>& points_in_target,
                                                   const PlanarPoseOptions& options) {
  options.Check();
  if (uv.size() != points_in_target.size()) {
    throw std::invalid_argument("EstimatePlanarTargetPose: uv and points_in_target differ in size");
  }
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> rays;
  std::vector<Eigen::Vector3d> used_points;
  std::vector<Eigen::Vector2d> used_uv;
  PlanarPose out;
  for (size_t i = 0; i < uv.size(); ++i) {
    if (std::abs(points_in_target[i].z()) > 1e-9) {
      throw std::invalid_argument("EstimatePlanarTargetPose: target points must have z = 0");
    }
    Eigen::Vector3d ray;
    if (!camera.Unproject(uv[i], &ray)) continue;
    object.emplace_back(points_in_target[i].x(), points_in_target[i].y(), 0.0);
    rays.emplace_back(ray.x(), ray.y());
    used_points.push_back(points_in_target[i]);
    used_uv.push_back(uv[i]);
    out.used.push_back(static_cast<int>(i));
  }
  if (static_cast<int>(object.size()) < options.min_points || !SpansPlane(used_points)) {
    return std::nullopt;
  }

  cv::Mat rvec, tvec;
  try {
    if (!cv::solvePnP(object, rays, cv::Mat::eye(3, 3, CV_64F), cv::noArray(), rvec, tvec, false,
                      cv::SOLVEPNP_IPPE)) {
      return std::nullopt;
    }
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  // pose = [angle-axis, translation] of cam_from_target, the TargetReprojectionCost layout.
  double pose[6];
  for (int k = 0; k < 3; ++k) {
    pose[k] = rvec.at<double>(k);
    pose[3 + k] = tvec.at<double>(k);
  }
  if (!(pose[5] > 0) || !std::isfinite(pose[0] + pose[1] + pose[2] + pose[5])) return std::nullopt;

  Eigen::Matrix3d rotation;
  ceres::AngleAxisToRotationMatrix(pose, ceres::ColumnMajorAdapter3x3(rotation.data()));
  const Rigid3d ippe(Eigen::Quaterniond(rotation), Eigen::Vector3d(pose[3], pose[4], pose[5]));
  Eigen::VectorXd r;
  Eigen::MatrixXd J;
  // Refinement: IPPE's pose minimises the error on the undistorted rays, close to the pixel
  // optimum, so Gauss-Newton from it usually reaches that optimum to rounding in 2-3 steps. Only
  // when it does not (a point behind the camera, a step that raised the cost far from the
  // optimum, no convergence in 10 steps) are Levenberg-Marquardt's damped steps run first.
  bool converged = false;
  if (options.refine && ResidualsAndJacobian(camera, ippe, used_points, used_uv, &r, &J)) {
    out.cam_from_target = Polish(camera, ippe, used_points, used_uv, &r, &J, &converged);
  }
  if (!converged) {
    if (options.refine) {
      std::array<double, kNumCameraParams> intrinsics = camera.params;
      ceres::Problem problem;
      for (size_t i = 0; i < used_uv.size(); ++i) {
        problem.AddResidualBlock(new AnalyticTargetReprojectionCost(camera.type, used_points[i], used_uv[i]),
                                 nullptr, intrinsics.data(), pose);
      }
      problem.SetParameterBlockConstant(intrinsics.data());
      ceres::Solver::Options solver_options;
      solver_options.linear_solver_type = ceres::DENSE_QR;
      solver_options.max_num_iterations = 20;
      solver_options.num_threads = 1;
      solver_options.logging_type = ceres::SILENT;
      ceres::Solver::Summary summary;
      ceres::Solve(solver_options, &problem, &summary);
      if (!summary.IsSolutionUsable()) return std::nullopt;
      ceres::AngleAxisToRotationMatrix(pose, ceres::ColumnMajorAdapter3x3(rotation.data()));
    }
    out.cam_from_target = Rigid3d(Eigen::Quaterniond(rotation), Eigen::Vector3d(pose[3], pose[4], pose[5]));
    // A point behind the camera: no pose.
    if (!ResidualsAndJacobian(camera, out.cam_from_target, used_points, used_uv, &r, &J)) return std::nullopt;
    if (options.refine)
      out.cam_from_target = Polish(camera, out.cam_from_target, used_points, used_uv, &r, &J);
  }
  out.num_points = static_cast<int>(used_uv.size());
  out.rms_px = std::sqrt(r.squaredNorm() / out.num_points);
  if (!(out.rms_px <= options.max_rms_px)) return std::nullopt;
  out.information = J.transpose() * J / (options.pixel_sigma_px * options.pixel_sigma_px);
  return out;
}

std::optional<Eigen::Matrix3d> EstimateTargetHomography(
    const std::vector<Eigen::Vector2d>& uv, const std::vector<Eigen::Vector3d>& points_in_target) {
  if (uv.size() != points_in_target.size()) {
    throw std::invalid_argument("EstimateTargetHomography: uv and points_in_target differ in size");
  }
  if (uv.size() < 4 || !SpansPlane(points_in_target)) return std::nullopt;
  std::vector<Eigen::Vector2d> board;
  board.reserve(points_in_target.size());
  for (const auto& p : points_in_target) board.push_back(p.head<2>());
  Eigen::Matrix3d H;
  if (!FitHomography(board, uv, &H) || !H.allFinite()) return std::nullopt;
  return H;
}

}  // namespace eurocalib::solvers
