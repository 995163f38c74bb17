// The solver's hot residuals with their Jacobians by hand (camera_imu_residuals.h's autodiff
// functors are their test, camera_imu_residuals_test.cc). Autodiff of ImuFunctor carries a Jet
// over all ~60 ambient parameters (3 passes of Jet<25>) through every Log/Exp of the SO(3)
// segment; here the SO(3) segment's Jacobians in its knots' tangents come from its O(N)
// recursion (spline::So3Segment::EvaluateWithJacobians) and the linear parts are written out:
//
//   IMU sample:  w = M_g w_b(R_i..R_{i+N-1}) ,  f = M_a R^T (s a_w - g_w)
//     a_w = sum_j b''_j p_j                    (p_j position knots, b'' the blending weights)
//     g_w = q_wg (0, 0, -|g|)                  (Eigen's q * v, differentiated in q's 4 coords)
//     bg = sum_j c_j bg_j, ba = sum_j c_j ba_j (bias knots, c the blending weights)
//     r_g = (gyro - w - bg) / sigma_g,  r_a = (accel - f - ba) / sigma_a
//   so with f_R = R^T v, v = s a_w - g_w, and the knots' left perturbations R_j <- Exp(d_j) R_j:
//     dr_g/dd_j = -M_g dw_b/dd_j,  dr_a/dd_j = -M_a R^T [v]x dR/dd_j   (dR: R's left tangent)
//     dr_a/dp_j = -M_a R^T s b''_j,  dr_a/dq_wg = M_a R^T dg_w/dq_wg,  dr_a/d|g| likewise,
//     dr_a/ds = -M_a R^T a_w,  dr_g/dbg_j = -c_j I,  dr_a/dba_j = -c_j I,
//     dr_g/dm_g,k = -E_k w_b,  dr_a/dm_a,k = -E_k f_R    (M linear in its params: M = sum m_k E_k)
//   (without IMU matrices M_g = M_a = I and s = 1), all times 1/sigma.
//
// A rotation block's tangent Jacobian goes to Ceres through RotationTangentToAmbient
// (calib/core/manifolds.h).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include <ceres/cost_function.h>
#include <ceres/jet.h>

#include "calib/core/manifolds.h"
#include "calib/solvers/camera_imu_residuals.h"

namespace eurocalib::solvers::camera_imu_internal {

// One IMU sample's gyro rows (accel = false) or accel rows with the Jacobians stated above, in
// ImuFunctor<N>'s blocks. Each half computes only what its rows need: the gyro rows w and its
// knot Jacobian (the spline's rate recursion), the accel rows R and its knot Jacobian, a_w, g_w.
//   Holds(b, accel): whether block b reaches those rows (the others have zero Jacobians there).
//   Evaluate: p[b] points at block b's values (a block the half does not hold is not read);
//   jac[b], for a held block, is null or the half's 3 x n row-major Jacobian in block b, written
//   in full.
template <int N>
struct ImuRows {
  static constexpr int kGravity = 2 * N + 2 * kBiasOrder;  // world_R_gravity, then |g|, M_g, M_a, s
  static bool Holds(int b, bool accel) {
    if (b < N) return true;                     // rotation knots
    if (b < 2 * N) return accel;                // position knots
    if (b < 2 * N + kBiasOrder) return !accel;  // gyro bias knots
    if (b == kGravity + 2) return !accel;       // M_g
    return accel;                               // accel bias, gravity, |g|, M_a, s
  }

  static bool Evaluate(const ImuFunctor<N>& f, bool accel, double const* const* p, double* residuals,
                       double* const* jac) {
    using Eigen::Matrix3d;
    using Eigen::Vector3d;
    using Out = Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor>;
    auto out = [&](int b, int n) {
      Eigen::Map<Out> m(jac[b], 3, n);
      m.setZero();
      return m;
    };
    const int o = kGravity;
    const Eigen::Matrix<double, kBiasOrder, 1> c =
        spline::RdSegment<kBiasOrder, 3>::M() * spline::PowerBasis<kBiasOrder>(f.ub, 0, f.inv_dtb);
    const int bias0 = 2 * N + (accel ? kBiasOrder : 0);
    Vector3d bias = Vector3d::Zero();
    for (int j = 0; j < kBiasOrder; ++j) bias += c[j] * Eigen::Map<const Vector3d>(p[bias0 + j]);
    const double is = accel ? f.inv_sigma_a : f.inv_sigma_g;
    const int m = accel ? 1 : 0;  // which IMU matrix: M_g (0) or M_a (1)
    const imu::MatrixShape shape = accel ? kShapes.accel : kShapes.gyro;
    const Matrix3d M = f.with_intrinsics ? imu::MatrixFromParams(shape, p[o + 2 + m]) : Matrix3d::Identity();
    Eigen::Quaterniond q;
    Eigen::Matrix<double, 3, 3 * N> d_knots;  // the predicted row triple in the knots' left tangents
    Vector3d x, pred;                         // x = w_b (gyro) or f_R (accel); pred = M x
    Vector3d acc_w = Vector3d::Zero();
    Eigen::Matrix<double, N, 1> b2;
    Eigen::Matrix<double, 3, 5> dg;
    Matrix3d MRt;
    double s = 1.0;
    if (!accel) {
      spline::So3Segment<N>::EvaluateWithJacobians(p, f.u, f.inv_dt, nullptr, &x, nullptr,
                                                   jac ? &d_knots : nullptr);
      pred = M * x;
      if (jac) d_knots = (M * d_knots).eval();
    } else {
      Eigen::Matrix<double, 3, 3 * N> d_rot;
      spline::So3Segment<N>::EvaluateWithJacobians(p, f.u, f.inv_dt, &q, nullptr, jac ? &d_rot : nullptr,
                                                   nullptr);
      const Matrix3d Rt = q.conjugate().toRotationMatrix();
      b2 = spline::RdSegment<N, 3>::M() * spline::PowerBasis<N>(f.u, 2, f.inv_dt);
      for (int j = 0; j < N; ++j) acc_w += b2[j] * Eigen::Map<const Vector3d>(p[N + j]);
      // g_w and its derivative in (q_wg's 4 coordinates, |g|).
      using G = ceres::Jet<double, 5>;
      Quat<G> q_wg;
      for (int k = 0; k < 4; ++k) q_wg.coeffs()[k] = G(p[o][k], k);
      const Vec3<G> g_jet = q_wg * Vec3<G>(G(0.0), G(0.0), -G(p[o + 1][0], 4));
      Vector3d g_w;
      for (int i = 0; i < 3; ++i) g_w[i] = g_jet[i].a, dg.row(i) = g_jet[i].v.transpose();
      if (f.with_intrinsics) s = p[o + 4][0];
      // f_R = R^T v: (Exp(e) R)^T v = R^T v + R^T [v]x e to first order.
      const Vector3d v = s * acc_w - g_w;
      x = Rt * v;
      pred = M * x;
      MRt = M * Rt;
      if (jac) d_knots = MRt * so3::Hat<double>(v) * d_rot;
    }
    const Vector3d& meas = accel ? f.accel : f.gyro;
    for (int i = 0; i < 3; ++i) residuals[i] = (meas[i] - (pred[i] + bias[i])) * is;
    if (jac == nullptr) return true;

    for (int j = 0; j < N; ++j) {
      if (jac[j] == nullptr) continue;
      out(j, 4) = -is * d_knots.template middleCols<3>(3 * j) *
                  RotationTangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[j]));
    }
    for (int j = 0; j < kBiasOrder; ++j) {
      if (jac[bias0 + j] != nullptr) out(bias0 + j, 3) = -is * c[j] * Matrix3d::Identity();
    }
    if (f.with_intrinsics && jac[o + 2 + m] != nullptr) {
      auto jm = out(o + 2 + m, imu::NumMatrixParams(shape));
      for (int k = 0; k < imu::NumMatrixParams(shape); ++k) {
        const std::array<int, 2> e = imu::MatrixEntry(shape, k);
        // d(M x)/dm_k = E_k x: entry (e0, e1) of M multiplies x[e1] into row e0.
        jm(e[0], k) = -is * x[e[1]];
      }
    }
    if (!accel) return true;
    for (int j = 0; j < N; ++j) {
      if (jac[N + j] != nullptr) out(N + j, 3) = -is * s * b2[j] * MRt;
    }
    if (jac[o] != nullptr) out(o, 4) = is * MRt * dg.template leftCols<4>();
    if (jac[o + 1] != nullptr) out(o + 1, 1) = is * MRt * dg.col(4);
    if (f.with_intrinsics && jac[o + 4] != nullptr) out(o + 4, 1) = -is * MRt * acc_w;
    return true;
  }
};

// ImuFunctor<N> (same blocks, same residuals, 6 rows) with the Jacobians stated above: its gyro
// rows and its accel rows from ImuRows, the blocks a half does not hold zero in its rows.
template <int N>
class ImuCost : public ceres::CostFunction {
 public:
  explicit ImuCost(const ImuFunctor<N>& f) : f_(f) {
    set_num_residuals(6);
    auto* sizes = mutable_parameter_block_sizes();
    for (int j = 0; j < N; ++j) sizes->push_back(4);
    for (int j = 0; j < N + 2 * kBiasOrder; ++j) sizes->push_back(3);
    sizes->push_back(4);
    sizes->push_back(1);
    if (f.with_intrinsics) {
      sizes->push_back(imu::NumMatrixParams(kShapes.gyro));
      sizes->push_back(imu::NumMatrixParams(kShapes.accel));
      sizes->push_back(1);
    }
  }

  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    if (jacobians == nullptr) return f_(p, residuals);  // residuals only: no Jets at all
    static constexpr int kMaxBlocks = 2 * N + 2 * kBiasOrder + 5;
    const int num_blocks = static_cast<int>(parameter_block_sizes().size());
    double* rows[kMaxBlocks];
    for (const bool accel : {false, true}) {
      for (int b = 0; b < num_blocks; ++b) {
        const int n = parameter_block_sizes()[b];
        rows[b] = nullptr;
        if (jacobians[b] == nullptr) continue;
        double* half = jacobians[b] + (accel ? 3 * n : 0);
        if (ImuRows<N>::Holds(b, accel))
          rows[b] = half;
        else
          std::fill(half, half + 3 * n, 0.0);
      }
      if (!ImuRows<N>::Evaluate(f_, accel, p, residuals + (accel ? 3 : 0), rows)) return false;
    }
    return true;
  }

 private:
  ImuFunctor<N> f_;
};

// One IMU sample's gyro rows or its accel rows alone, as its own residual block (the solver
// adds both, gyro first, so the rows keep their order). Each row reaches only some of
// ImuCost's blocks (ImuRows::Holds); as one 6-row block the zero cross terms would enter Ceres'
// J^T J, whose cost grows with the square of a block's columns (51 for one 6-row sample, 24 and
// 39 for the two halves). Its blocks are those ImuRows::Holds, in ImuFunctor's order.
template <int N>
class ImuRowsCost : public ceres::CostFunction {
 public:
  static bool Holds(int b, bool accel) { return ImuRows<N>::Holds(b, accel); }

  ImuRowsCost(const ImuFunctor<N>& f, bool accel) : f_(f), accel_(accel) {
    set_num_residuals(3);
    const std::vector<int32_t> sizes = ImuCost<N>(f).parameter_block_sizes();
    num_full_blocks_ = static_cast<int>(sizes.size());
    for (int b = 0; b < num_full_blocks_; ++b) {
      if (Holds(b, accel)) mutable_parameter_block_sizes()->push_back(sizes[b]);
    }
  }

  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    static constexpr int kMaxBlocks = 2 * N + 2 * kBiasOrder + 5;
    const double* full_p[kMaxBlocks];
    double* full_j[kMaxBlocks];
    for (int b = 0, k = 0; b < num_full_blocks_; ++b) {
      const bool held = Holds(b, accel_);
      full_p[b] = held ? p[k] : nullptr;
      full_j[b] = held && jacobians != nullptr ? jacobians[k] : nullptr;
      k += held ? 1 : 0;
    }
    return ImuRows<N>::Evaluate(f_, accel_, full_p, residuals, jacobians != nullptr ? full_j : nullptr);
  }

 private:
  ImuFunctor<N> f_;
  bool accel_;
  int num_full_blocks_ = 0;
};

// FramePoseFunctor<N> (same blocks, same residuals) with the Jacobians by hand. With the body
// pose (R_wb, p) at t = t_cam + offset, body_from_cam = (R_br R_rc, R_br t_rc + t_br) and
// world_from_cam (R_wc, t_wc) = (R_wb R_bc, R_wb t_bc + p), cam_from_world = (R_wc^T, -R_wc^T t_wc),
//   e_R = Log(R_cw R^^T),  e_t = -R_cw t_wc - t^,  r = L^T e.
// A left perturbation R_wc <- Exp(eps) R_wc gives R_cw R^^T <- (R_cw R^^T) Exp(-R^ eps), so
//   de_R/deps = -Jr(e_R)^-1 R^,  de_t/deps = -R_cw [t_wc]x,  de_t/dt_wc = -R_cw;
// and in the blocks (left perturbations; the rotation knots' from the spline's recursion):
//   R_wb <- Exp(a) R_wb:   eps = a,          dt_wc = -[R_wb t_bc]x a
//   R_br <- Exp(b) R_br:   eps = R_wb b,     dt_wc = -R_wb [R_br t_rc]x b
//   t_br, p_j:             dt_wc = R_wb dt_br,  dt_wc = b_j dp_j  (b_j the blending weights)
//   offset:                eps = R_wb w_b,   dt_wc = -[R_wb t_bc]x R_wb w_b + dp/dt
// (the time derivative of R_wb is R_wb [w_b]x: a left rate of R_wb w_b). Only the N knots of
// the segment the shifted time falls in have nonzero Jacobians.
template <int N>
class FramePoseCost : public ceres::CostFunction {
 public:
  static constexpr int kKnots = FrameGeometry<N>::kKnots;
  explicit FramePoseCost(const FramePoseFunctor<N>& f) : f_(f) {
    set_num_residuals(6);
    auto* sizes = mutable_parameter_block_sizes();
    for (int j = 0; j < 2 * kKnots; ++j) sizes->push_back(j < kKnots ? 4 : 3);
    sizes->push_back(4);
    sizes->push_back(3);
    sizes->push_back(1);
  }

  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    using Eigen::Matrix3d;
    using Eigen::Vector3d;
    if (!f_(p, residuals)) return false;  // the functor's own residual
    if (jacobians == nullptr) return true;
    int seg;
    double u;
    if (!f_.grid.Locate(f_.t_cam + p[2 * kKnots + 2][0], N, &seg, &u)) return false;
    const int j0 = seg - f_.first_knot;
    if (j0 < 0 || j0 > kKnots - N) return false;
    const double inv_dt = 1.0 / f_.grid.dt;
    Eigen::Quaterniond q_wb;
    Vector3d w_b;
    Eigen::Matrix<double, 3, 3 * N> d_rot;
    spline::So3Segment<N>::EvaluateWithJacobians(p + j0, u, inv_dt, &q_wb, &w_b, &d_rot, nullptr);
    const Vector3d p_wb = spline::RdSegment<N, 3>::Evaluate(p + kKnots + j0, u, inv_dt, 0);
    const Vector3d v_wb = spline::RdSegment<N, 3>::Evaluate(p + kKnots + j0, u, inv_dt, 1);
    const Eigen::Matrix<double, N, 1> weight =
        spline::RdSegment<N, 3>::M() * spline::PowerBasis<N>(u, 0, inv_dt);
    const Eigen::Map<const Eigen::Quaterniond> q_br(p[2 * kKnots]);
    const Eigen::Map<const Vector3d> t_br(p[2 * kKnots + 1]);
    const Matrix3d R_wb = q_wb.toRotationMatrix(), R_br = q_br.toRotationMatrix();
    const Eigen::Quaterniond q_bc = q_br * f_.ref_from_cam.rotation;
    const Vector3d r_t_rc = R_br * f_.ref_from_cam.translation;  // R_br t_rc
    const Vector3d t_bc = r_t_rc + t_br;
    const Eigen::Quaterniond q_cw = (q_wb * q_bc).conjugate();
    const Vector3d t_wc = R_wb * t_bc + p_wb;
    const Matrix3d R_cw = q_cw.toRotationMatrix();
    const Vector3d e_r = so3::Log<double>(q_cw * f_.q_hat.conjugate());
    // d e / d eps and d e / d t_wc (6 x 3 each), already through L^T.
    Eigen::Matrix<double, 6, 3> de_deps, de_dt;
    de_deps.topRows<3>() = -so3::RightJacobian(e_r).inverse() * f_.q_hat.toRotationMatrix();
    de_deps.bottomRows<3>() = -R_cw * so3::Hat<double>(t_wc);
    de_dt.topRows<3>().setZero();
    de_dt.bottomRows<3>() = -R_cw;
    de_deps = f_.Lt * de_deps;
    de_dt = f_.Lt * de_dt;
    const Matrix3d hat_wb_tbc = so3::Hat<double>(Vector3d(R_wb * t_bc));
    const Eigen::Matrix<double, 6, 3> de_da = de_deps - de_dt * hat_wb_tbc;  // R_wb's left tangent
    using Out = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>;
    for (int b = 0; b < 2 * kKnots + 3; ++b) {
      if (jacobians[b] == nullptr) continue;
      const int n = parameter_block_sizes()[b];
      Eigen::Map<Out> out(jacobians[b], 6, n);
      const int j = b < kKnots ? b : b - kKnots;
      if (b < 2 * kKnots && (j < j0 || j >= j0 + N)) {
        out.setZero();
      } else if (b < kKnots) {
        out = de_da * d_rot.template middleCols<3>(3 * (j - j0)) *
              RotationTangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[b]));
      } else if (b < 2 * kKnots) {
        out = weight[j - j0] * de_dt;
      } else if (b == 2 * kKnots) {
        out = (de_deps * R_wb - de_dt * R_wb * so3::Hat<double>(r_t_rc)) *
              RotationTangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[b]));
      } else if (b == 2 * kKnots + 1) {
        out = de_dt * R_wb;
      } else {
        out = de_da * (R_wb * w_b) + de_dt * v_wb;
      }
    }
    return true;
  }

 private:
  FramePoseFunctor<N> f_;
};

}  // namespace eurocalib::solvers::camera_imu_internal
