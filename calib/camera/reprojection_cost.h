// Ceres cost functors for the reprojection of a known target point (calib/camera/camera_model.h).
//
// A frame f shows the planar target at pose cam0_from_target_f; camera c sits at cam_from_cam0_c
// (identity for cam0). A corner observed at uv in camera c gives the residual
//   r = pi_c(K_c, cam_from_cam0_c * cam0_from_target_f * X) - uv     [px]
// with X the corner's point in the target frame and pi_c the camera model.
//
// Parameter blocks:
//   intrinsics         [8]  fu fv cu cv d0 d1 d2 d3 (the CameraModel layout)
//   cam0_from_target   [6]  angle-axis (rad) then translation (m); a target pose per frame
//   cam_from_cam0_q    [4]  unit quaternion, Eigen storage x y z w (ceres::EigenQuaternionManifold)
//   cam_from_cam0_t    [3]  m
// The rotations are Jet-safe (ceres/rotation.h, Eigen quaternion maps), so autodiff applies.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/camera/camera_model.h"

namespace eurocalib {

// Observation of target point X in the reference camera (cam0) of frame f.
struct TargetReprojectionCost {
  TargetReprojectionCost(CameraModelType type, const Eigen::Vector3d& point_in_target,
                         const Eigen::Vector2d& uv)
      : type_(type), point_in_target_(point_in_target), uv_(uv) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* cam_from_target, T* residual) const {
    const T x[3] = {T(point_in_target_.x()), T(point_in_target_.y()), T(point_in_target_.z())};
    T p[3];
    ceres::AngleAxisRotatePoint(cam_from_target, x, p);
    p[0] += cam_from_target[3];
    p[1] += cam_from_target[4];
    p[2] += cam_from_target[5];
    T uv[2];
    if (!ProjectPoint(type_, intrinsics, p, uv)) return false;
    residual[0] = uv[0] - T(uv_.x());
    residual[1] = uv[1] - T(uv_.y());
    return true;
  }

  static ceres::CostFunction* Create(CameraModelType type, const Eigen::Vector3d& point_in_target,
                                     const Eigen::Vector2d& uv) {
    return new ceres::AutoDiffCostFunction<TargetReprojectionCost, 2, kNumCameraParams, 6>(
        new TargetReprojectionCost(type, point_in_target, uv));
  }

 private:
  CameraModelType type_;
  Eigen::Vector3d point_in_target_;
  Eigen::Vector2d uv_;
};

// Observation in camera c != cam0: the point goes through cam_from_cam0 first.
struct RigTargetReprojectionCost {
  RigTargetReprojectionCost(CameraModelType type, const Eigen::Vector3d& point_in_target,
                            const Eigen::Vector2d& uv)
      : type_(type), point_in_target_(point_in_target), uv_(uv) {}

  template <typename T>
  bool operator()(const T* intrinsics, const T* cam0_from_target, const T* cam_from_cam0_q,
                  const T* cam_from_cam0_t, T* residual) const {
    const T x[3] = {T(point_in_target_.x()), T(point_in_target_.y()), T(point_in_target_.z())};
    T p0[3];
    ceres::AngleAxisRotatePoint(cam0_from_target, x, p0);
    const Eigen::Matrix<T, 3, 1> point_in_cam0(p0[0] + cam0_from_target[3],
                                               p0[1] + cam0_from_target[4],
                                               p0[2] + cam0_from_target[5]);
    const Eigen::Map<const Eigen::Quaternion<T>> q(cam_from_cam0_q);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t(cam_from_cam0_t);
    const Eigen::Matrix<T, 3, 1> point_in_cam = q * point_in_cam0 + t;
    T uv[2];
    if (!ProjectPoint(type_, intrinsics, point_in_cam.data(), uv)) return false;
    residual[0] = uv[0] - T(uv_.x());
    residual[1] = uv[1] - T(uv_.y());
    return true;
  }

  static ceres::CostFunction* Create(CameraModelType type, const Eigen::Vector3d& point_in_target,
                                     const Eigen::Vector2d& uv) {
    return new ceres::AutoDiffCostFunction<RigTargetReprojectionCost, 2, kNumCameraParams, 6, 4, 3>(
        new RigTargetReprojectionCost(type, point_in_target, uv));
  }

 private:
  CameraModelType type_;
  Eigen::Vector3d point_in_target_;
  Eigen::Vector2d uv_;
};

}  // namespace eurocalib
