// Uniform B-splines of order N (degree N-1) in R^D and cumulative B-splines on SO(3), as small
// Jet-safe templates (Ceres differentiates the cost functions that call them).
//
// Knots k_0 .. k_{K-1} are uniformly spaced by dt starting at t0. Time t lies in segment
// i = floor((t - t0) / dt) with u = (t - t0)/dt - i in [0, 1); segment i blends knots i .. i+N-1,
// so the spline is defined on [t0, t0 + (K - N + 1) dt] (the end point belongs to the last
// segment with u = 1).
//
// Blending (Qin 2000): with U = [1, u, ..., u^{N-1}]^T,
//   p(u) = sum_j b_j(u) k_{i+j},       b = M U,
//   M_{j,n} = C(N-1, n)/(N-1)! sum_{s=j}^{N-1} (-1)^{s-j} C(N, s-j) (N-1-s)^{N-1-n}.
// Cumulative form (Kim et al. 1995; Sommer et al. 2020 for the derivatives):
//   p(u) = k_i + sum_{j=1}^{N-1} l_j(u) (k_{i+j} - k_{i+j-1}),  l = Mc U, Mc_{j,n} = sum_{s>=j} M_{s,n}
//   R(u) = R_i prod_{j=1}^{N-1} A_j,   A_j = Exp(l_j(u) d_j),  d_j = Log(R_{i+j-1}^{-1} R_{i+j}).
// Body angular velocity w = (R^T dR/dt)^v and acceleration follow the recursion (j = 1..N-1,
// w_0 = a_0 = 0):
//   w_j = A_j^T w_{j-1} + l'_j d_j
//   a_j = A_j^T a_{j-1} + l''_j d_j + w_j x (l'_j d_j)
// (differentiate R_j = R_{j-1} A_j with A_j^T dA_j/dt = [l'_j d_j]x, which commutes with A_j).
#pragma once

#include <cmath>
#include <stdexcept>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/so3.h"

namespace eurocalib::spline {

// The value part of a double or of a ceres::Jet (used to pick the segment; the fraction u keeps
// its derivative so that a time shift is differentiable).
inline double ScalarPart(double x) { return x; }
template <typename J>
double ScalarPart(const J& x) {
  return x.a;
}

inline double Binomial(int n, int k) {
  if (k < 0 || k > n) return 0.0;
  double r = 1.0;
  for (int i = 1; i <= k; ++i) r = r * (n - k + i) / i;
  return r;
}

// M (rows: knot j, columns: power n of u) of the uniform B-spline of order N.
template <int N>
Eigen::Matrix<double, N, N> BlendingMatrix() {
  Eigen::Matrix<double, N, N> m;
  double fact = 1.0;
  for (int i = 2; i < N; ++i) fact *= i;
  for (int j = 0; j < N; ++j) {
    for (int n = 0; n < N; ++n) {
      double sum = 0.0;
      for (int s = j; s < N; ++s) {
        sum += ((s - j) % 2 ? -1.0 : 1.0) * Binomial(N, s - j) * std::pow(N - 1 - s, N - 1 - n);
      }
      m(j, n) = Binomial(N - 1, n) * sum / fact;
    }
  }
  return m;
}

template <int N>
Eigen::Matrix<double, N, N> CumulativeBlendingMatrix() {
  const Eigen::Matrix<double, N, N> m = BlendingMatrix<N>();
  Eigen::Matrix<double, N, N> c;
  for (int j = 0; j < N; ++j) c.row(j) = m.bottomRows(N - j).colwise().sum();
  return c;
}

// d^k/du^k of [1, u, ..., u^{N-1}], scaled by inv_dt^k (derivative in time).
template <int N, typename T>
Eigen::Matrix<T, N, 1> PowerBasis(const T& u, int derivative, double inv_dt) {
  Eigen::Matrix<T, N, 1> p = Eigen::Matrix<T, N, 1>::Zero();
  double scale = 1.0;
  for (int k = 0; k < derivative; ++k) scale *= inv_dt;
  for (int n = derivative; n < N; ++n) {
    double c = 1.0;
    for (int k = 0; k < derivative; ++k) c *= (n - k);
    T un = T(1);
    for (int k = 0; k < n - derivative; ++k) un = un * u;
    p[n] = T(c * scale) * un;
  }
  return p;
}

// Uniform knot vector: where a time falls.
struct KnotGrid {
  double t0 = 0.0;  // s, time of knot 0
  double dt = 0.1;  // s, knot spacing
  int num_knots = 0;

  double MinTime(int order) const {
    (void)order;
    return t0;
  }
  double MaxTime(int order) const { return t0 + (num_knots - order + 1) * dt; }
  // Segment index and fraction for time t (T = double or Jet); false outside the spline.
  template <typename T>
  bool Locate(const T& t, int order, int* segment, T* u) const {
    const double s = (ScalarPart(t) - t0) / dt;
    const int last = num_knots - order;
    if (!(s >= 0.0) || last < 0) return false;
    int i = static_cast<int>(std::floor(s));
    if (i > last) {
      if (s > last + 1 + 1e-9) return false;
      i = last;  // the end point belongs to the last segment
    }
    *segment = i;
    *u = (t - T(t0)) / T(dt) - T(static_cast<double>(i));
    return true;
  }
};

// One segment of an R^D spline: knots[j] points at D coefficients of knot i+j.
template <int N, int D>
struct RdSegment {
  using Mat = Eigen::Matrix<double, N, N>;
  static const Mat& M() {
    static const Mat m = BlendingMatrix<N>();
    return m;
  }
  // Value (derivative = 0), velocity (1) or acceleration (2) in units per s^derivative.
  template <typename T>
  static Eigen::Matrix<T, D, 1> Evaluate(const T* const* knots, const T& u, double inv_dt, int derivative) {
    const Eigen::Matrix<T, N, 1> b = M().template cast<T>() * PowerBasis<N>(u, derivative, inv_dt);
    Eigen::Matrix<T, D, 1> out = Eigen::Matrix<T, D, 1>::Zero();
    for (int j = 0; j < N; ++j) out += b[j] * Eigen::Map<const Eigen::Matrix<T, D, 1>>(knots[j]);
    return out;
  }
};

// One segment of a cumulative SO(3) spline: knots[j] points at a unit quaternion (x, y, z, w,
// Eigen order) of knot i+j. Any of the outputs may be null.
template <int N>
struct So3Segment {
  using Mat = Eigen::Matrix<double, N, N>;
  static const Mat& Mc() {
    static const Mat m = CumulativeBlendingMatrix<N>();
    return m;
  }
  template <typename T>
  static void Evaluate(const T* const* knots, const T& u, double inv_dt, so3::Quat<T>* rotation,
                       so3::Vec3<T>* omega_body, so3::Vec3<T>* alpha_body) {
    const Eigen::Matrix<T, N, N> mc = Mc().template cast<T>();
    const Eigen::Matrix<T, N, 1> l = mc * PowerBasis<N>(u, 0, inv_dt);
    Eigen::Matrix<T, N, 1> l1, l2;
    if (omega_body || alpha_body) l1 = mc * PowerBasis<N>(u, 1, inv_dt);
    if (alpha_body) l2 = mc * PowerBasis<N>(u, 2, inv_dt);

    so3::Quat<T> r = Eigen::Map<const so3::Quat<T>>(knots[0]);
    so3::Vec3<T> w = so3::Vec3<T>::Zero();
    so3::Vec3<T> a = so3::Vec3<T>::Zero();
    for (int j = 1; j < N; ++j) {
      const so3::Quat<T> q_prev = Eigen::Map<const so3::Quat<T>>(knots[j - 1]);
      const so3::Quat<T> q_next = Eigen::Map<const so3::Quat<T>>(knots[j]);
      const so3::Vec3<T> d = so3::Log<T>(q_prev.conjugate() * q_next);
      const so3::Quat<T> aj = so3::Exp<T>((l[j] * d).eval());
      r = r * aj;
      if (omega_body || alpha_body) {
        const so3::Quat<T> aj_inv = aj.conjugate();
        const so3::Vec3<T> dw = l1[j] * d;
        w = aj_inv * w + dw;
        if (alpha_body) a = aj_inv * a + l2[j] * d + w.cross(dw);
      }
    }
    if (rotation) *rotation = r;
    if (omega_body) *omega_body = w;
    if (alpha_body) *alpha_body = a;
  }

  // Rotation R and body angular velocity w (as Evaluate) with their Jacobians in the left
  // perturbations R_k <- Exp(e_k) R_k of the N knots (Basalt's O(N) scheme, Sommer et al. 2020):
  // column block k of d_rotation is the left tangent of R (Exp(dR) R), of d_omega that of w.
  //   d_j = Log(R_{j-1}^T R_j):  dd_j = Jl(d_j)^-1 R_{j-1}^T (e_j - e_{j-1})
  //     (R_{j-1}^T Exp(e) R_j = Exp(R_{j-1}^T e) Exp(d_j), Log(Exp(x) Exp(d)) = d + Jl(d)^-1 x)
  //   A_j(d_j + h) = A_j Exp(G_j h),  G_j = l_j Jr(l_j d_j)
  //   R = R_0 A_1 .. A_{N-1}:  dR = e_0 + sum_j P_j G_j dd_j,  P_j = R_0 A_1 .. A_j
  //   w = w_{N-1}, w_j = A_j^T w_{j-1} + l'_j d_j:
  //     dw = sum_j S_j (l'_j I + [A_j^T w_{j-1}]x G_j) dd_j,  S_j = (A_{j+1} .. A_{N-1})^T
  //   ((A_j Exp(G h))^T y = Exp(-G h) A_j^T y = A_j^T y + [A_j^T y]x G h to first order).
  // Any output may be null: the products P_j are formed only for d_rotation, the rate recursion
  // only for omega_body or d_omega (an IMU sample's gyro rows need w, its accel rows R).
  static void EvaluateWithJacobians(const double* const* knots, double u, double inv_dt,
                                    Eigen::Quaterniond* rotation, Eigen::Vector3d* omega_body,
                                    Eigen::Matrix<double, 3, 3 * N>* d_rotation,
                                    Eigen::Matrix<double, 3, 3 * N>* d_omega) {
    using Eigen::Matrix3d;
    using Eigen::Vector3d;
    const bool rate = omega_body != nullptr || d_omega != nullptr;
    const bool jacobians = d_rotation != nullptr || d_omega != nullptr;
    const Mat& mc = Mc();
    const Eigen::Matrix<double, N, 1> l = mc * PowerBasis<N>(u, 0, inv_dt);
    Eigen::Matrix<double, N, 1> l1 = Eigen::Matrix<double, N, 1>::Zero();
    if (rate) l1 = mc * PowerBasis<N>(u, 1, inv_dt);
    Matrix3d P[N], A[N], G[N], D[N];
    Vector3d wa[N];  // A_j^T w_{j-1}
    Eigen::Quaterniond r = Eigen::Map<const Eigen::Quaterniond>(knots[0]);
    Vector3d w = Vector3d::Zero();
    for (int j = 1; j < N; ++j) {
      const Eigen::Quaterniond q_prev = Eigen::Map<const Eigen::Quaterniond>(knots[j - 1]);
      const Eigen::Quaterniond q_next = Eigen::Map<const Eigen::Quaterniond>(knots[j]);
      const Vector3d d = so3::Log<double>(q_prev.conjugate() * q_next);
      const Vector3d ld = l[j] * d;
      const Eigen::Quaterniond aj = so3::Exp<double>(ld);
      r = r * aj;
      if (d_rotation) P[j] = r.toRotationMatrix();
      if (rate) {
        A[j] = aj.toRotationMatrix();
        wa[j] = A[j].transpose() * w;
        w = wa[j] + l1[j] * d;
      }
      if (jacobians) {
        G[j] = l[j] * so3::RightJacobian(ld);
        D[j] = so3::LeftJacobian(d).inverse() * q_prev.toRotationMatrix().transpose();
      }
    }
    if (rotation) *rotation = r;
    if (omega_body) *omega_body = w;
    if (d_rotation) {
      d_rotation->setZero();
      d_rotation->template leftCols<3>() = Matrix3d::Identity();
      for (int j = N - 1; j >= 1; --j) {
        const Matrix3d dr = P[j] * G[j] * D[j];
        d_rotation->template middleCols<3>(3 * j) += dr;
        d_rotation->template middleCols<3>(3 * (j - 1)) -= dr;
      }
    }
    if (d_omega) {
      d_omega->setZero();
      Matrix3d S = Matrix3d::Identity();
      for (int j = N - 1; j >= 1; --j) {
        const Matrix3d dw = S * (l1[j] * Matrix3d::Identity() + so3::Hat<double>(wa[j]) * G[j]) * D[j];
        d_omega->template middleCols<3>(3 * j) += dw;
        d_omega->template middleCols<3>(3 * (j - 1)) -= dw;
        S = S * A[j].transpose();
      }
    }
  }
};

// Double-precision containers (initialisation, plots, tests). The cost functions evaluate
// segments directly on Ceres parameter blocks.
template <int N, int D>
class RdSpline {
 public:
  using Vec = Eigen::Matrix<double, D, 1>;
  RdSpline() = default;
  RdSpline(double t0, double dt, std::vector<Vec> knots) : knots_(std::move(knots)) {
    grid_.t0 = t0;
    grid_.dt = dt;
    grid_.num_knots = static_cast<int>(knots_.size());
    if (dt <= 0.0 || grid_.num_knots < N) throw std::invalid_argument("RdSpline: dt <= 0 or too few knots");
  }
  const KnotGrid& grid() const { return grid_; }
  std::vector<Vec>& knots() { return knots_; }
  const std::vector<Vec>& knots() const { return knots_; }
  double MinTime() const { return grid_.MinTime(N); }
  double MaxTime() const { return grid_.MaxTime(N); }
  // derivative 0, 1 or 2; throws outside [MinTime, MaxTime].
  Vec Evaluate(double t, int derivative = 0) const {
    int i;
    double u;
    if (!grid_.Locate(t, N, &i, &u)) throw std::out_of_range("RdSpline: time outside the spline");
    const double* k[N];
    for (int j = 0; j < N; ++j) k[j] = knots_[i + j].data();
    return RdSegment<N, D>::Evaluate(k, u, 1.0 / grid_.dt, derivative);
  }

 private:
  KnotGrid grid_;
  std::vector<Vec> knots_;
};

template <int N>
class So3Spline {
 public:
  So3Spline() = default;
  So3Spline(double t0, double dt, std::vector<Eigen::Quaterniond> knots) : knots_(std::move(knots)) {
    grid_.t0 = t0;
    grid_.dt = dt;
    grid_.num_knots = static_cast<int>(knots_.size());
    if (dt <= 0.0 || grid_.num_knots < N) throw std::invalid_argument("So3Spline: dt <= 0 or too few knots");
  }
  const KnotGrid& grid() const { return grid_; }
  std::vector<Eigen::Quaterniond>& knots() { return knots_; }
  const std::vector<Eigen::Quaterniond>& knots() const { return knots_; }
  double MinTime() const { return grid_.MinTime(N); }
  double MaxTime() const { return grid_.MaxTime(N); }
  // Rotation, body angular velocity (rad/s) and body angular acceleration (rad/s^2) at t; any
  // output may be null; throws outside [MinTime, MaxTime].
  void Evaluate(double t, Eigen::Quaterniond* rotation, Eigen::Vector3d* omega_body,
                Eigen::Vector3d* alpha_body = nullptr) const {
    int i;
    double u;
    if (!grid_.Locate(t, N, &i, &u)) throw std::out_of_range("So3Spline: time outside the spline");
    const double* k[N];
    for (int j = 0; j < N; ++j) k[j] = knots_[i + j].coeffs().data();
    So3Segment<N>::Evaluate(k, u, 1.0 / grid_.dt, rotation, omega_body, alpha_body);
  }
  Eigen::Quaterniond Rotation(double t) const {
    Eigen::Quaterniond q;
    Evaluate(t, &q, nullptr);
    return q;
  }
  Eigen::Vector3d AngularVelocityBody(double t) const {
    Eigen::Vector3d w;
    Evaluate(t, nullptr, &w);
    return w;
  }

 private:
  KnotGrid grid_;
  std::vector<Eigen::Quaterniond> knots_;
};

}  // namespace eurocalib::spline
