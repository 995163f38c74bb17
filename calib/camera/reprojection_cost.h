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
//   cam_from_cam0_q    [4]  unit quaternion, Eigen storage x y z w (NewRotationManifold,
//                            calib/core/manifolds.h)
//   cam_from_cam0_t    [3]  m
// The rotations are Jet-safe (ceres/rotation.h, Eigen quaternion maps), so autodiff applies.
#pragma once

#include <utility>
#include <vector>

#include <ceres/cost_function.h>
#include <ceres/rotation.h>
#include <ceres/sized_cost_function.h>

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
                                     const Eigen::Vector2d& uv);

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
    const Eigen::Matrix<T, 3, 1> point_in_cam0(p0[0] + cam0_from_target[3], p0[1] + cam0_from_target[4],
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
                                     const Eigen::Vector2d& uv);

 private:
  CameraModelType type_;
  Eigen::Vector3d point_in_target_;
  Eigen::Vector2d uv_;
};

// The same residuals with hand-written Jacobians (about 5x faster than autodiff; tested against
// the autodiff functors above in camera_model_test.cc). Derivation, with P0 = R_f X + t_f the
// point in cam0 and P = R_c P0 + t_c the point in camera c:
//   d uv / d P    = diag(fu, fv) * D * [[1/z, 0, -x/z^2], [0, 1/z, -y/z^2]]   (x, y, z = P)
//                   with D the 2x2 Jacobian of the distortion at the normalised point;
//   d P / d t_c   = I;   d P / d t_f = R_c;
//   d P / d w_f   = -R_c R_f [X]x J_r(w_f)   (angle-axis w_f, J_r the right Jacobian of SO(3));
//   d P / d q_c   for R_c p = p + 2 w (v x p) + 2 v x (v x p), q = (v, w) as Eigen evaluates it:
//                   d/dv = -2 w [p]x + 2 ((v.p) I + v p^T - 2 p v^T),  d/dw = 2 v x p.
namespace reprojection_internal {

// uv, d uv / d intrinsics (2x8 row-major) and d uv / d P (2x3 row-major) at point P.
bool ProjectWithJacobians(CameraModelType type, const double* k, const Eigen::Vector3d& P, double* uv,
                          double* J_k, Eigen::Matrix<double, 2, 3>* J_P);

// What an analytic cost observes: the target point X at pixel uv in a camera of model `type`.
struct Observation {
  CameraModelType type;
  Eigen::Vector3d X;
  Eigen::Vector2d uv;
};

}  // namespace reprojection_internal

class AnalyticTargetReprojectionCost : public ceres::SizedCostFunction<2, kNumCameraParams, 6> {
 public:
  AnalyticTargetReprojectionCost(CameraModelType type, const Eigen::Vector3d& point_in_target,
                                 const Eigen::Vector2d& uv)
      : obs_{type, point_in_target, uv} {}

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  reprojection_internal::Observation obs_;
};

class AnalyticRigTargetReprojectionCost : public ceres::SizedCostFunction<2, kNumCameraParams, 6, 4, 3> {
 public:
  AnalyticRigTargetReprojectionCost(CameraModelType type, const Eigen::Vector3d& point_in_target,
                                    const Eigen::Vector2d& uv)
      : obs_{type, point_in_target, uv} {}

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  reprojection_internal::Observation obs_;
};

// All the corners one camera sees in one frame as one residual block: r = [r_1; ...; r_N], the
// residuals and Jacobians of the two costs above (cam0: blocks [K, pose]; another camera: [K, pose,
// q_c, t_c]), with the frame's rotations computed once and Ceres' per-block overhead paid once per
// frame instead of once per corner. With huber_px > 0 each corner is robustified on its own:
// r~_i = sqrt(rho(s_i) / s_i) r_i with s_i = |r_i|^2 and Huber's rho(s) = s (s <= b^2), 2 b sqrt(s) - b^2
// (else), so that 1/2 |r~|^2 = 1/2 sum_i rho(s_i), the robust cost itself, and its exact Jacobian
// dr~_i = (w I + 2 w' r_i r_i^T) J_i with w = sqrt(rho / s), w' = dw / ds.
class FrameTargetReprojectionCost : public ceres::CostFunction {
 public:
  FrameTargetReprojectionCost(CameraModelType type, bool rig, double huber_px,
                              std::vector<reprojection_internal::Observation> obs)
      : type_(type), rig_(rig), huber_(huber_px), obs_(std::move(obs)) {
    set_num_residuals(2 * static_cast<int>(obs_.size()));
    *mutable_parameter_block_sizes() =
        rig ? std::vector<int32_t>{kNumCameraParams, 6, 4, 3} : std::vector<int32_t>{kNumCameraParams, 6};
  }

  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  CameraModelType type_;
  bool rig_;
  double huber_;
  std::vector<reprojection_internal::Observation> obs_;
};

}  // namespace eurocalib
