// The residual functors of the camera-IMU solver (calib/solvers/camera_imu.h states the
// residuals they compute), in a header so that their Jacobians are tested on their own against
// central differences (camera_imu_residuals_test.cc). All are templated on the scalar for
// Ceres' autodiff; the pose-spline ones on the spline order N.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/camera/camera_model.h"
#include "calib/core/rigid3d.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/spline/bspline.h"

namespace eurocalib::solvers::camera_imu_internal {

using so3::Quat;
using so3::Vec3;
using spline::KnotGrid;

constexpr imu::ImuMatrixShapes kShapes = imu::kAccelerometerDefinesBody;
constexpr int kBiasOrder = 4;
// Extra pose knots each side of a frame's initial segment, so that the time offset can move the
// evaluation point by up to one knot spacing within one solve (the problem is rebuilt between
// solves around the current offset).
constexpr int kSegmentMargin = 1;

// Parameter layout of the pose spline: knots k..k+n-1 as n rotation blocks
// (Eigen quaternion x y z w) followed by n position blocks (m).

// IMU sample at body time t (fixed segment: IMU stamps are the time reference).
//   blocks: N rot, N pos, 4 gyro-bias knots, 4 accel-bias knots, world_R_gravity (4), |g| (1),
//           [M_g, M_a (imu::kAccelerometerDefinesBody), target scale s (1)]
template <int N>
struct ImuFunctor {
  double u, inv_dt, ub, inv_dtb;
  Eigen::Vector3d gyro, accel;
  double inv_sigma_g, inv_sigma_a;
  bool with_intrinsics;

  template <typename T>
  bool operator()(T const* const* p, T* r) const {
    Quat<T> q_wb;
    Vec3<T> w_b;
    spline::So3Segment<N>::template Evaluate<T>(p, T(u), inv_dt, &q_wb, &w_b, nullptr);
    const Vec3<T> acc_w = spline::RdSegment<N, 3>::template Evaluate<T>(p + N, T(u), inv_dt, 2);
    const Vec3<T> bg = spline::RdSegment<kBiasOrder, 3>::template Evaluate<T>(p + 2 * N, T(ub), inv_dtb, 0);
    const Vec3<T> ba =
        spline::RdSegment<kBiasOrder, 3>::template Evaluate<T>(p + 2 * N + kBiasOrder, T(ub), inv_dtb, 0);
    const Eigen::Map<const Quat<T>> q_wg(p[2 * N + 2 * kBiasOrder]);
    const Vec3<T> g_w = q_wg * Vec3<T>(T(0), T(0), -p[2 * N + 2 * kBiasOrder + 1][0]);
    Vec3<T> f_b = q_wb.conjugate() * (acc_w - g_w);
    if (with_intrinsics) {
      const T* mg = p[2 * N + 2 * kBiasOrder + 2];
      const T* ma = p[2 * N + 2 * kBiasOrder + 3];
      const T scale = p[2 * N + 2 * kBiasOrder + 4][0];
      w_b = (imu::MatrixFromParams(kShapes.gyro, mg) * w_b).eval();
      f_b = (imu::MatrixFromParams(kShapes.accel, ma) * (q_wb.conjugate() * (scale * acc_w - g_w))).eval();
    }
    for (int i = 0; i < 3; ++i) {
      r[i] = (T(gyro[i]) - (w_b[i] + bg[i])) * T(inv_sigma_g);
      r[3 + i] = (T(accel[i]) - (f_b[i] + ba[i])) * T(inv_sigma_a);
    }
    return true;
  }
};

// Where camera c sees the world at camera time t_cam: cam_from_world at body time t_cam + d.
//   blocks: n = N + 2 margin rot, n pos, q_B_ref (4), t_B_ref (3), time offset (1)
template <int N>
struct FrameGeometry {
  static constexpr int kKnots = N + 2 * kSegmentMargin;
  KnotGrid grid;
  int first_knot = 0;
  double t_cam = 0.0;
  Rigid3d ref_from_cam;

  // false if the shifted time leaves the knots this block holds.
  template <typename T>
  bool CamFromWorld(T const* const* p, Quat<T>* q_cw, Vec3<T>* t_cw) const {
    const T t = T(t_cam) + p[2 * kKnots + 2][0];
    int seg;
    T u;
    if (!grid.Locate(t, N, &seg, &u)) return false;
    const int j = seg - first_knot;
    if (j < 0 || j > kKnots - N) return false;
    Quat<T> q_wb;
    spline::So3Segment<N>::template Evaluate<T>(p + j, u, 1.0 / grid.dt, &q_wb, nullptr, nullptr);
    const Vec3<T> p_wb = spline::RdSegment<N, 3>::template Evaluate<T>(p + kKnots + j, u, 1.0 / grid.dt, 0);
    const Eigen::Map<const Quat<T>> q_bref(p[2 * kKnots]);
    const Eigen::Map<const Vec3<T>> t_bref(p[2 * kKnots + 1]);
    // body_from_cam = body_from_ref * ref_from_cam; cam_from_world = (world_from_body * body_from_cam)^-1
    const Quat<T> q_bc = q_bref * ref_from_cam.rotation.cast<T>();
    const Vec3<T> t_bc = q_bref * ref_from_cam.translation.cast<T>() + t_bref;
    const Quat<T> q_wc = q_wb * q_bc;
    const Vec3<T> t_wc = q_wb * t_bc + p_wb;
    *q_cw = q_wc.conjugate();
    *t_cw = -(*q_cw * t_wc);
    return true;
  }
};

// Exact form: every corner of the frame, (pi(cam_from_world X) - uv) / sigma_px.
template <int N>
struct FrameCornersFunctor : FrameGeometry<N> {
  CameraModel model;
  const std::vector<Eigen::Vector3d>* points = nullptr;
  const std::vector<Eigen::Vector2d>* uv = nullptr;
  double inv_sigma = 1.0;

  template <typename T>
  bool operator()(T const* const* p, T* r) const {
    Quat<T> q;
    Vec3<T> t;
    if (!this->CamFromWorld(p, &q, &t)) return false;
    const Eigen::Matrix<T, 3, 3> R = q.toRotationMatrix();
    T intr[kNumCameraParams];
    for (int i = 0; i < kNumCameraParams; ++i) intr[i] = T(model.params[i]);
    for (size_t k = 0; k < points->size(); ++k) {
      const Vec3<T> x = R * (*points)[k].template cast<T>() + t;
      T pred[2];
      if (!ProjectPoint(model.type, intr, x.data(), pred)) return false;
      r[2 * k] = (pred[0] - T((*uv)[k].x())) * T(inv_sigma);
      r[2 * k + 1] = (pred[1] - T((*uv)[k].y())) * T(inv_sigma);
    }
    return true;
  }
};

// Compressed form (default): the frame's corners only see the 6-dof pose cam_from_world, so
// their cost is, to second order about the frame's own best pose (R^, t^),
//   sum |r_k|^2 / sigma^2 = c + e^T H e,  e = [Log(R R^^T); t - t^],  H = J^T J / sigma^2
// with J the corners' Jacobian in e at (R^, t^). The residual is L^T e with H = L L^T: six
// numbers per frame instead of two per corner, and the same optimum and covariance as long as
// the pose stays within the (sub-mm) region where the projection is linear in e.
template <int N>
struct FramePoseFunctor : FrameGeometry<N> {
  Eigen::Quaterniond q_hat;
  Eigen::Vector3d t_hat;
  Eigen::Matrix<double, 6, 6> Lt;  // L^T

  template <typename T>
  bool operator()(T const* const* p, T* r) const {
    Quat<T> q;
    Vec3<T> t;
    if (!this->CamFromWorld(p, &q, &t)) return false;
    Eigen::Matrix<T, 6, 1> e;
    e.template head<3>() = so3::Log<T>(q * q_hat.conjugate().cast<T>());
    e.template tail<3>() = t - t_hat.cast<T>();
    Eigen::Map<Eigen::Matrix<T, 6, 1>> out(r);
    out = Lt.cast<T>() * e;
    return true;
  }
};

// Random-walk prior between consecutive bias knots.
struct BiasWalkFunctor {
  double inv_sigma;
  template <typename T>
  bool operator()(const T* a, const T* b, T* r) const {
    for (int i = 0; i < 3; ++i) r[i] = (b[i] - a[i]) * T(inv_sigma);
    return true;
  }
};

}  // namespace eurocalib::solvers::camera_imu_internal
