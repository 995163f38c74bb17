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

// ImuFunctor<N> (same blocks, same residuals) with the Jacobians stated above.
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
    using Eigen::Matrix3d;
    using Eigen::Vector3d;
    Eigen::Quaterniond q;
    Vector3d w;
    Eigen::Matrix<double, 3, 3 * N> d_rot, d_omega;  // in the knots' left tangents
    spline::So3Segment<N>::EvaluateWithJacobians(p, f_.u, f_.inv_dt, &q, &w, &d_rot, &d_omega);
    const Matrix3d Rt = q.conjugate().toRotationMatrix();

    const int o = 2 * N + 2 * kBiasOrder;  // first block after the biases: world_R_gravity
    const Eigen::Matrix<double, N, 1> b2 =
        spline::RdSegment<N, 3>::M() * spline::PowerBasis<N>(f_.u, 2, f_.inv_dt);
    const Eigen::Matrix<double, kBiasOrder, 1> c =
        spline::RdSegment<kBiasOrder, 3>::M() * spline::PowerBasis<kBiasOrder>(f_.ub, 0, f_.inv_dtb);
    Vector3d acc_w = Vector3d::Zero(), bg = Vector3d::Zero(), ba = Vector3d::Zero();
    for (int j = 0; j < N; ++j) acc_w += b2[j] * Eigen::Map<const Vector3d>(p[N + j]);
    for (int j = 0; j < kBiasOrder; ++j) {
      bg += c[j] * Eigen::Map<const Vector3d>(p[2 * N + j]);
      ba += c[j] * Eigen::Map<const Vector3d>(p[2 * N + kBiasOrder + j]);
    }
    // g_w and its derivative in (q_wg's 4 coordinates, |g|).
    using G = ceres::Jet<double, 5>;
    Quat<G> q_wg;
    for (int k = 0; k < 4; ++k) q_wg.coeffs()[k] = G(p[o][k], k);
    const Vec3<G> g_jet = q_wg * Vec3<G>(G(0.0), G(0.0), -G(p[o + 1][0], 4));
    Vector3d g_w;
    Eigen::Matrix<double, 3, 5> dg;
    for (int i = 0; i < 3; ++i) g_w[i] = g_jet[i].a, dg.row(i) = g_jet[i].v.transpose();

    const double s = f_.with_intrinsics ? p[o + 4][0] : 1.0;
    const Matrix3d Mg =
        f_.with_intrinsics ? imu::MatrixFromParams(kShapes.gyro, p[o + 2]) : Matrix3d::Identity();
    const Matrix3d Ma =
        f_.with_intrinsics ? imu::MatrixFromParams(kShapes.accel, p[o + 3]) : Matrix3d::Identity();
    // f_R = R^T v: (Exp(e) R)^T v = R^T v + R^T [v]x e to first order.
    const Vector3d v = s * acc_w - g_w;
    const Vector3d f = Rt * v;
    Eigen::Matrix<double, 6, 3 * N> j_rot;  // predicted (w, f) in the knots' tangents
    j_rot.template topRows<3>() = Mg * d_omega;
    j_rot.template bottomRows<3>() = Ma * Rt * so3::Hat<double>(v) * d_rot;
    const Vector3d w_pred = Mg * w, f_pred = Ma * f;
    const double isg = f_.inv_sigma_g, isa = f_.inv_sigma_a;
    for (int i = 0; i < 3; ++i) {
      residuals[i] = (f_.gyro[i] - (w_pred[i] + bg[i])) * isg;
      residuals[3 + i] = (f_.accel[i] - (f_pred[i] + ba[i])) * isa;
    }

    // Row-major 6 x n output of block b, zeroed; rows 0-2 scaled by -isg, rows 3-5 by -isa.
    using Out = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>;
    auto out = [&](int b, int n) {
      Eigen::Map<Out> m(jacobians[b], 6, n);
      m.setZero();
      return m;
    };
    const Eigen::Matrix<double, 6, 6> W =
        (Eigen::Matrix<double, 6, 1>() << -isg, -isg, -isg, -isa, -isa, -isa).finished().asDiagonal();
    for (int j = 0; j < N; ++j) {
      if (jacobians[j] == nullptr) continue;
      out(j, 4) = W * j_rot.template middleCols<3>(3 * j) *
                  RotationTangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[j]));
    }
    const Matrix3d MaRt = Ma * Rt;
    for (int j = 0; j < N; ++j) {
      if (jacobians[N + j] != nullptr) out(N + j, 3).template bottomRows<3>() = -isa * s * b2[j] * MaRt;
    }
    for (int j = 0; j < kBiasOrder; ++j) {
      if (jacobians[2 * N + j] != nullptr)
        out(2 * N + j, 3).template topRows<3>() = -isg * c[j] * Matrix3d::Identity();
      if (jacobians[2 * N + kBiasOrder + j] != nullptr)
        out(2 * N + kBiasOrder + j, 3).template bottomRows<3>() = -isa * c[j] * Matrix3d::Identity();
    }
    if (jacobians[o] != nullptr) out(o, 4).template bottomRows<3>() = isa * MaRt * dg.template leftCols<4>();
    if (jacobians[o + 1] != nullptr) out(o + 1, 1).template bottomRows<3>() = isa * MaRt * dg.col(4);
    if (!f_.with_intrinsics) return true;
    for (int m = 0; m < 2; ++m) {
      const imu::MatrixShape shape = m == 0 ? kShapes.gyro : kShapes.accel;
      if (jacobians[o + 2 + m] == nullptr) continue;
      auto jm = out(o + 2 + m, imu::NumMatrixParams(shape));
      for (int k = 0; k < imu::NumMatrixParams(shape); ++k) {
        const std::array<int, 2> e = imu::MatrixEntry(shape, k);
        // d(M x)/dm_k = E_k x: entry (e0, e1) of M multiplies x[e1] into row e0.
        jm(3 * m + e[0], k) = (m == 0 ? -isg * w[e[1]] : -isa * f[e[1]]);
      }
    }
    if (jacobians[o + 4] != nullptr) out(o + 4, 1).template bottomRows<3>() = -isa * MaRt * acc_w;
    return true;
  }

 private:
  ImuFunctor<N> f_;
};

// One IMU sample's gyro rows or its accel rows alone, as its own residual block (the solver
// adds both, gyro first, so the rows keep their order). Each row reaches only some of
// ImuCost's blocks (gyro: rotation knots, gyro bias, M_g; accel: the rest but the gyro bias and
// M_g); as one 6-row block the zero cross terms would enter Ceres' J^T J, whose cost grows with
// the square of a block's columns (51 for one 6-row sample, 24 and 39 for the two halves).
// Evaluates ImuCost with zeros in the blocks it does not hold: those reach only the other rows.
template <int N>
class ImuRowsCost : public ceres::CostFunction {
 public:
  // Whether ImuCost's block b reaches the accel rows (accel) or the gyro rows (!accel).
  static bool Holds(int b, bool accel) {
    const int o = 2 * N + 2 * kBiasOrder;       // world_R_gravity
    if (b < N) return true;                     // rotation knots
    if (b < 2 * N) return accel;                // position knots
    if (b < 2 * N + kBiasOrder) return !accel;  // gyro bias knots
    if (b == o + 2) return !accel;              // M_g
    return accel;                               // accel bias, gravity, |g|, M_a, s
  }

  ImuRowsCost(const ImuFunctor<N>& f, bool accel) : full_(f), accel_(accel) {
    set_num_residuals(3);
    const std::vector<int32_t>& sizes = full_.parameter_block_sizes();
    for (int b = 0; b < static_cast<int>(sizes.size()); ++b) {
      if (Holds(b, accel)) mutable_parameter_block_sizes()->push_back(sizes[b]);
    }
  }

  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    static constexpr double kZeros[9] = {};
    static constexpr int kMaxBlocks = 2 * N + 2 * kBiasOrder + 5;
    const int num_blocks = static_cast<int>(full_.parameter_block_sizes().size());
    const double* full_p[kMaxBlocks];
    double* full_j[kMaxBlocks];
    double storage[kMaxBlocks][6 * 9];
    int held[kMaxBlocks];  // this cost's block index of full block b, or -1
    for (int b = 0, k = 0; b < num_blocks; ++b) {
      held[b] = Holds(b, accel_) ? k++ : -1;
      full_p[b] = held[b] >= 0 ? p[held[b]] : kZeros;
      full_j[b] =
          held[b] >= 0 && jacobians != nullptr && jacobians[held[b]] != nullptr ? storage[b] : nullptr;
    }
    double r[6];
    if (!full_.Evaluate(full_p, r, jacobians != nullptr ? full_j : nullptr)) return false;
    const int row0 = accel_ ? 3 : 0;
    for (int i = 0; i < 3; ++i) residuals[i] = r[row0 + i];
    if (jacobians == nullptr) return true;
    for (int b = 0; b < num_blocks; ++b) {
      if (full_j[b] == nullptr) continue;
      const int n = full_.parameter_block_sizes()[b];
      std::copy(full_j[b] + row0 * n, full_j[b] + (row0 + 3) * n, jacobians[held[b]]);
    }
    return true;
  }

 private:
  ImuCost<N> full_;
  bool accel_;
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
    Eigen::Matrix<double, 3, 3 * N> d_rot, d_omega;
    spline::So3Segment<N>::EvaluateWithJacobians(p + j0, u, inv_dt, &q_wb, &w_b, &d_rot, &d_omega);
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
