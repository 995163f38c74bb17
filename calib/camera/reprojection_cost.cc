// The cost functions of reprojection_cost.h: the autodiff ones instantiated here once, and the
// analytic ones' Evaluate defined here, rather than compiled again in every file that includes the
// header (the maths is stated there).
#include "calib/camera/reprojection_cost.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <ceres/autodiff_cost_function.h>
#include <ceres/rotation.h>

#include "calib/core/so3.h"

namespace eurocalib {

ceres::CostFunction* TargetReprojectionCost::Create(CameraModelType type,
                                                    const Eigen::Vector3d& point_in_target,
                                                    const Eigen::Vector2d& uv) {
  return new ceres::AutoDiffCostFunction<TargetReprojectionCost, 2, kNumCameraParams, 6>(
      new TargetReprojectionCost(type, point_in_target, uv));
}

ceres::CostFunction* RigTargetReprojectionCost::Create(CameraModelType type,
                                                       const Eigen::Vector3d& point_in_target,
                                                       const Eigen::Vector2d& uv) {
  return new ceres::AutoDiffCostFunction<RigTargetReprojectionCost, 2, kNumCameraParams, 6, 4, 3>(
      new RigTargetReprojectionCost(type, point_in_target, uv));
}

namespace reprojection_internal {

// uv, d uv / d intrinsics (2x8 row-major) and d uv / d P (2x3 row-major) at point P.
bool ProjectWithJacobians(CameraModelType type, const double* k, const Eigen::Vector3d& P, double* uv,
                          double* J_k, Eigen::Matrix<double, 2, 3>* J_P) {
  if (P.z() < kMinDepth) return false;
  const double iz = 1.0 / P.z();
  const double x = P.x() * iz, y = P.y() * iz;
  const double r2 = x * x + y * y;
  double xd, yd;
  Eigen::Matrix2d D;
  double dk[2][4];  // d(xd, yd) / d distortion coefficients
  const double* d = k + 4;
  if (type == CameraModelType::kPinholeRadtan) {
    const double radial = 1 + d[0] * r2 + d[1] * r2 * r2;
    const double dradial = d[0] + 2 * d[1] * r2;  // d radial / d r2
    xd = x * radial + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x);
    yd = y * radial + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y;
    D(0, 0) = radial + 2 * x * x * dradial + 2 * d[2] * y + 6 * d[3] * x;
    D(0, 1) = 2 * x * y * dradial + 2 * d[2] * x + 2 * d[3] * y;
    D(1, 0) = 2 * x * y * dradial + 2 * d[2] * x + 2 * d[3] * y;
    D(1, 1) = radial + 2 * y * y * dradial + 6 * d[2] * y + 2 * d[3] * x;
    dk[0][0] = x * r2, dk[0][1] = x * r2 * r2, dk[0][2] = 2 * x * y, dk[0][3] = r2 + 2 * x * x;
    dk[1][0] = y * r2, dk[1][1] = y * r2 * r2, dk[1][2] = r2 + 2 * y * y, dk[1][3] = 2 * x * y;
  } else {
    if (r2 < 1e-18) {
      xd = x, yd = y;
      D.setIdentity();
      for (auto& row : dk)
        for (double& v : row) v = 0;
    } else {
      const double r = std::sqrt(r2);
      const double th = std::atan(r);
      const double t2 = th * th;
      const double poly = 1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3])));
      const double thd = th * poly;
      const double dthd = 1 + t2 * (3 * d[0] + t2 * (5 * d[1] + t2 * (7 * d[2] + t2 * 9 * d[3])));
      const double s = thd / r;
      const double ds_dr = (dthd / (1 + r2) * r - thd) / r2;
      xd = s * x, yd = s * y;
      D(0, 0) = s + ds_dr * x * x / r;
      D(0, 1) = ds_dr * x * y / r;
      D(1, 0) = D(0, 1);
      D(1, 1) = s + ds_dr * y * y / r;
      double tp = th * t2;  // theta^(2i+1), i = 1..4
      for (int i = 0; i < 4; ++i, tp *= t2) {
        dk[0][i] = x * tp / r;
        dk[1][i] = y * tp / r;
      }
    }
  }
  uv[0] = k[0] * xd + k[2];
  uv[1] = k[1] * yd + k[3];
  if (J_k) {
    double* a = J_k;      // row u
    double* b = J_k + 8;  // row v
    a[0] = xd, a[1] = 0, a[2] = 1, a[3] = 0;
    b[0] = 0, b[1] = yd, b[2] = 0, b[3] = 1;
    for (int i = 0; i < 4; ++i) {
      a[4 + i] = k[0] * dk[0][i];
      b[4 + i] = k[1] * dk[1][i];
    }
  }
  if (J_P) {
    Eigen::Matrix<double, 2, 3> N;
    N << iz, 0, -x * iz, 0, iz, -y * iz;
    *J_P = Eigen::Vector2d(k[0], k[1]).asDiagonal() * D * N;
  }
  return true;
}

namespace {

// R(w) and J_r(w) of the last angle-axis w seen on this thread. A frame's corners are evaluated
// one after another (Ceres keeps the residuals of an eliminated block together), so the rotation
// of a frame is computed once per evaluation instead of once per corner. Keyed on the values of
// w, so every result is the same bit for bit whatever the order of evaluation.
struct FrameRotation {
  double w[3] = {std::numeric_limits<double>::quiet_NaN(), 0, 0};
  Eigen::Matrix3d R, Jr;
};

const FrameRotation& RotationOf(const double* w) {
  static thread_local FrameRotation last;
  if (!(w[0] == last.w[0] && w[1] == last.w[1] && w[2] == last.w[2])) {
    ceres::AngleAxisToRotationMatrix(w, ceres::ColumnMajorAdapter3x3(last.R.data()));
    last.Jr = so3::RightJacobian(Eigen::Vector3d(w[0], w[1], w[2]));
    std::copy(w, w + 3, last.w);
  }
  return last;
}

// The target point X through the frame's pose [w_f (angle-axis), t_f]: P0 = R(w_f) X + t_f, with
// R and the right Jacobian J_r(w_f) (calib/core/so3.h) for the pose block of the Jacobian.
struct PosedPoint {
  PosedPoint(const double* pose, const Eigen::Vector3d& X) : X(X) {
    const FrameRotation& rot = RotationOf(pose);
    R = rot.R;
    Jr = rot.Jr;
    P0 = R * X + Eigen::Vector3d(pose[3], pose[4], pose[5]);
  }
  // d uv / d [w_f, t_f] (2x6 row-major) from J = d uv / d P0: [-J R [X]x J_r, J].
  void PoseJacobian(const Eigen::Matrix<double, 2, 3>& J, double* out) const {
    Eigen::Map<Eigen::Matrix<double, 2, 6, Eigen::RowMajor>> J_pose(out);
    J_pose.leftCols<3>() = -J * R * so3::Hat<double>(X) * Jr;
    J_pose.rightCols<3>() = J;
  }
  Eigen::Vector3d X;
  Eigen::Matrix3d R, Jr;
  Eigen::Vector3d P0;
};

// r = pi(k, P) - uv for the point P in the observing camera, with d r / d k (2x8 row-major) and
// d r / d P when `J_k` / `J_P` are given. False behind the camera.
bool Residual(CameraModelType type, const double* k, const Eigen::Vector3d& P, const Eigen::Vector2d& uv,
              double* r, double* J_k, Eigen::Matrix<double, 2, 3>* J_P) {
  double projected[2];
  if (!ProjectWithJacobians(type, k, P, projected, J_k, J_P)) return false;
  r[0] = projected[0] - uv.x();
  r[1] = projected[1] - uv.y();
  return true;
}

}  // namespace

}  // namespace reprojection_internal

bool AnalyticTargetReprojectionCost::Evaluate(double const* const* parameters, double* residuals,
                                              double** jacobians) const {
  const reprojection_internal::PosedPoint p(parameters[1], obs_.X);
  Eigen::Matrix<double, 2, 3> J_P;
  const bool want = jacobians != nullptr;
  if (!reprojection_internal::Residual(obs_.type, parameters[0], p.P0, obs_.uv, residuals,
                                       want ? jacobians[0] : nullptr, want ? &J_P : nullptr)) {
    return false;
  }
  if (want && jacobians[1]) p.PoseJacobian(J_P, jacobians[1]);
  return true;
}

bool AnalyticRigTargetReprojectionCost::Evaluate(double const* const* parameters, double* residuals,
                                                 double** jacobians) const {
  using reprojection_internal::PosedPoint;
  const PosedPoint p(parameters[1], obs_.X);
  const Eigen::Map<const Eigen::Quaterniond> q(parameters[2]);
  const Eigen::Map<const Eigen::Vector3d> t_c(parameters[3]);
  const Eigen::Vector3d& P0 = p.P0;
  Eigen::Matrix<double, 2, 3> J_P;
  if (!reprojection_internal::Residual(obs_.type, parameters[0], q * P0 + t_c, obs_.uv, residuals,
                                       jacobians ? jacobians[0] : nullptr, jacobians ? &J_P : nullptr)) {
    return false;
  }
  const bool want = jacobians != nullptr;
  if (!want) return true;
  // The rotation exactly as Eigen applies q (unit or not): R_c p = p + 2w(v x p) + 2 v x (v x p).
  const Eigen::Vector3d v = q.vec();
  const double w = q.w();
  const Eigen::Matrix3d V = so3::Hat<double>(v);
  if (jacobians[1]) p.PoseJacobian(J_P * (Eigen::Matrix3d::Identity() + 2 * w * V + 2 * V * V), jacobians[1]);
  if (jacobians[2]) {
    Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>> J(jacobians[2]);
    const Eigen::Matrix3d dv =
        -2 * w * so3::Hat<double>(P0) +
        2 * (v.dot(P0) * Eigen::Matrix3d::Identity() + v * P0.transpose() - 2 * P0 * v.transpose());
    J.leftCols<3>() = J_P * dv;
    J.col(3) = J_P * (2 * v.cross(P0));
  }
  if (jacobians[3]) {
    Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> J(jacobians[3]);
    J = J_P;
  }
  return true;
}

bool FrameTargetReprojectionCost::Evaluate(double const* const* parameters, double* residuals,
                                           double** jacobians) const {
  using reprojection_internal::PosedPoint;
  const double* k = parameters[0];
  const Eigen::Quaterniond q = rig_ ? Eigen::Quaterniond(Eigen::Map<const Eigen::Quaterniond>(parameters[2]))
                                    : Eigen::Quaterniond::Identity();
  const Eigen::Vector3d t_c =
      rig_ ? Eigen::Vector3d(Eigen::Map<const Eigen::Vector3d>(parameters[3])) : Eigen::Vector3d::Zero();
  const Eigen::Vector3d v = q.vec();
  const double w = q.w();
  const Eigen::Matrix3d V = so3::Hat<double>(v);
  const Eigen::Matrix3d R_c = Eigen::Matrix3d::Identity() + 2 * w * V + 2 * V * V;  // as Eigen applies q
  const int n = static_cast<int>(obs_.size());
  for (int i = 0; i < n; ++i) {
    const PosedPoint p(parameters[1], obs_[i].X);
    const Eigen::Vector3d P = rig_ ? Eigen::Vector3d(q * p.P0 + t_c) : p.P0;
    double* r = residuals + 2 * i;
    Eigen::Matrix<double, 2, 8, Eigen::RowMajor> J_k;
    Eigen::Matrix<double, 2, 3> J_P;
    if (!reprojection_internal::Residual(type_, k, P, obs_[i].uv, r, jacobians ? J_k.data() : nullptr,
                                         jacobians ? &J_P : nullptr)) {
      return false;
    }
    // Huber's weight w = sqrt(rho / s) and, for the Jacobian, the 2x2 factor w I + 2 w' r r^T.
    Eigen::Map<Eigen::Vector2d> ri(r);
    const double s = ri.squaredNorm();
    Eigen::Matrix2d A = Eigen::Matrix2d::Identity();
    if (huber_ > 0 && s > huber_ * huber_) {
      const double b = huber_, root = std::sqrt(s);
      const double w2 = 2 * b / root - b * b / s;
      const double wt = std::sqrt(w2);
      const double dw = (-b / (s * root) + b * b / (s * s)) / (2 * wt);
      A = wt * Eigen::Matrix2d::Identity() + 2 * dw * ri * ri.transpose();
      ri *= wt;
    }
    if (!jacobians) continue;
    if (jacobians[0]) {
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 8, Eigen::RowMajor>> J(jacobians[0], 2 * n, 8);
      J.middleRows<2>(2 * i) = A * J_k;
    }
    const Eigen::Matrix<double, 2, 3> AJ = A * J_P;
    if (jacobians[1]) {
      Eigen::Matrix<double, 2, 6, Eigen::RowMajor> J_pose;
      p.PoseJacobian(rig_ ? Eigen::Matrix<double, 2, 3>(AJ * R_c) : AJ, J_pose.data());
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor>>(jacobians[1], 2 * n, 6)
          .middleRows<2>(2 * i) = J_pose;
    }
    if (!rig_) continue;
    if (jacobians[2]) {
      const Eigen::Matrix3d dv =
          -2 * w * so3::Hat<double>(p.P0) +
          2 * (v.dot(p.P0) * Eigen::Matrix3d::Identity() + v * p.P0.transpose() - 2 * p.P0 * v.transpose());
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>> J(jacobians[2], 2 * n, 4);
      J.block<2, 3>(2 * i, 0) = AJ * dv;
      J.block<2, 1>(2 * i, 3) = AJ * (2 * v.cross(p.P0));
    }
    if (jacobians[3]) {
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>>(jacobians[3], 2 * n, 3)
          .middleRows<2>(2 * i) = AJ;
    }
  }
  return true;
}

}  // namespace eurocalib
