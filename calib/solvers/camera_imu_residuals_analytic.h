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
// A rotation block's tangent Jacobian J_tan (left perturbation, calib/core/manifolds.h) is handed
// to Ceres in its 4 ambient coordinates as J_tan 4 P^T, P = d(Exp(d) q)/dd at 0 =
// 1/2 [q_w I - [q_v]x; -q_v^T] with P^T P = I/4: Ceres' product with P gives back J_tan.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include <ceres/cost_function.h>
#include <ceres/jet.h>

#include "calib/solvers/camera_imu_residuals.h"

namespace eurocalib::solvers::camera_imu_internal {

// 4 P^T of a unit quaternion (see above): tangent Jacobian times this = ambient Jacobian.
inline Eigen::Matrix<double, 3, 4> TangentToAmbient(const Eigen::Quaterniond& q) {
  Eigen::Matrix<double, 3, 4> m;
  m.leftCols<3>() = 2.0 * (q.w() * Eigen::Matrix3d::Identity() + so3::Hat<double>(q.vec()));
  m.col(3) = -2.0 * q.vec();
  return m;
}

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
                  TangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[j]));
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

// FramePoseFunctor<N> (same blocks, same residuals) differentiated by one Jet over the
// 3N + 10 directions it actually depends on, instead of autodiff's ambient coordinates of all
// its blocks (64 for N = 4: 3 passes of Jet<25>): the tangents of the N rotation knots of the
// segment the shifted frame time falls in (left perturbation), the body position p, the tangent
// of ref_R_body (left), its translation and the time offset. The other margin knots have zero
// Jacobians. p = sum_j b_j(u) p_j enters linearly, so the N position knots share the 3
// directions of p: each knot is seeded with the unit derivative, and since sum_j b_j = 1 the
// Jet carries dr/dp, of which dr/dp_j = b_j dr/dp (u's own derivative, from the offset, is not
// touched by these directions). The functor itself is evaluated on these Jets, so the residual
// is the same code; rotation blocks are handed to Ceres as J_tan 4 P^T (see the top of this file).
template <int N>
class FramePoseCost : public ceres::CostFunction {
 public:
  static constexpr int kKnots = FrameGeometry<N>::kKnots;
  static constexpr int kDirections = 3 * N + 10;
  explicit FramePoseCost(const FramePoseFunctor<N>& f) : f_(f) {
    set_num_residuals(6);
    auto* sizes = mutable_parameter_block_sizes();
    for (int j = 0; j < 2 * kKnots; ++j) sizes->push_back(j < kKnots ? 4 : 3);
    sizes->push_back(4);
    sizes->push_back(3);
    sizes->push_back(1);
  }

  bool Evaluate(double const* const* p, double* residuals, double** jacobians) const override {
    if (jacobians == nullptr) return f_(p, residuals);  // residuals only: no Jets at all
    using J = ceres::Jet<double, kDirections>;
    // The segment (first active knot j) at the current offset, as the functor will find it.
    int seg;
    double u;
    if (!f_.grid.Locate(f_.t_cam + p[2 * kKnots + 2][0], N, &seg, &u)) return false;
    const int j0 = seg - f_.first_knot;
    if (j0 < 0 || j0 > kKnots - N) return false;
    // Jet-valued copies of every block: variables on the active ones, constants elsewhere.
    std::array<std::array<J, 4>, 2 * kKnots + 3> x;
    auto constant = [&](int b, int n) {
      for (int k = 0; k < n; ++k) x[b][k] = J(p[b][k]);
    };
    auto rotation = [&](int b, int first) {
      Vec3<J> d;
      for (int k = 0; k < 3; ++k) d[k] = J(0.0, first + k);
      const Quat<J> q = so3::Exp<J>(d) * Eigen::Map<const Eigen::Quaterniond>(p[b]).cast<J>();
      for (int k = 0; k < 4; ++k) x[b][k] = q.coeffs()[k];
    };
    auto vector = [&](int b, int n, int first) {
      for (int k = 0; k < n; ++k) x[b][k] = J(p[b][k], first + k);
    };
    for (int j = 0; j < kKnots; ++j) {
      const bool active = j >= j0 && j < j0 + N;
      if (active)
        rotation(j, 3 * (j - j0)), vector(kKnots + j, 3, 3 * N);  // the shared directions of p
      else
        constant(j, 4), constant(kKnots + j, 3);
    }
    rotation(2 * kKnots, 3 * N + 3);
    vector(2 * kKnots + 1, 3, 3 * N + 6);
    vector(2 * kKnots + 2, 1, 3 * N + 9);
    const J* xp[2 * kKnots + 3];
    for (int b = 0; b < 2 * kKnots + 3; ++b) xp[b] = x[b].data();
    J r[6];
    if (!f_(xp, r)) return false;
    for (int i = 0; i < 6; ++i) residuals[i] = r[i].a;
    const Eigen::Matrix<double, N, 1> weight =
        spline::RdSegment<N, 3>::M() * spline::PowerBasis<N>(u, 0, 1.0 / f_.grid.dt);
    Eigen::Matrix<double, 6, kDirections> jt;
    for (int i = 0; i < 6; ++i) jt.row(i) = r[i].v.transpose();
    using Out = Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>;
    for (int b = 0; b < 2 * kKnots + 3; ++b) {
      if (jacobians[b] == nullptr) continue;
      const int n = parameter_block_sizes()[b];
      Eigen::Map<Out> out(jacobians[b], 6, n);
      const int j = b < kKnots ? b : b - kKnots;
      if (b < 2 * kKnots && (j < j0 || j >= j0 + N)) {
        out.setZero();
      } else if (b < kKnots) {
        out = jt.template middleCols<3>(3 * (j - j0)) *
              TangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[b]));
      } else if (b < 2 * kKnots) {
        out = weight[j - j0] * jt.template middleCols<3>(3 * N);
      } else if (b == 2 * kKnots) {
        out = jt.template middleCols<3>(3 * N + 3) *
              TangentToAmbient(Eigen::Map<const Eigen::Quaterniond>(p[b]));
      } else {
        out = jt.middleCols(b == 2 * kKnots + 1 ? 3 * N + 6 : 3 * N + 9, n);
      }
    }
    return true;
  }

 private:
  FramePoseFunctor<N> f_;
};

}  // namespace eurocalib::solvers::camera_imu_internal
