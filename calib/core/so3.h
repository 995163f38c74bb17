// SO(3) on unit quaternions (Hamilton, Eigen storage x y z w): the one home of exp, log, hat,
// the Jacobians and the rotation angle. Every function is a template where Ceres differentiates
// through it (Jet-safe); the rest take doubles.
//
//   Exp(w) = [cos(|w|/2), sin(|w|/2) w/|w|]     w: rotation vector (axis * angle, rad)
//   Log(q) = 2 atan2(|v|, q_w) v/|v|             v = q.vec(), after flipping to q_w >= 0,
//                                                so |Log(q)| <= pi
//   Hat(w) x = w x x
//   Jl(w) = I + (1 - cos t)/t^2 Hat(w) + (t - sin t)/t^3 Hat(w)^2,   t = |w|
//     (left Jacobian: Exp(w + d) = Exp(Jl(w) d) Exp(w) to first order in d)
//   Jr(w) = Jl(-w)   (right Jacobian: Exp(w + d) = Exp(w) Exp(Jr(w) d))
//
// Near the identity Exp and Log use Taylor series in |w|^2 (|v|^2): the square root is never
// taken at zero, so value and derivatives stay finite where autodiff would see d sqrt(x)/dx = inf.
//
// Names follow the frames a rotation connects (data_specs/conventions.md): `b_R_a` or
// `b_from_a` maps a vector in frame a into frame b; composition b_R_c = b_R_a * a_R_c.
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace eurocalib::so3 {

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Mat3 = Eigen::Matrix<T, 3, 3>;
template <typename T>
using Quat = Eigen::Quaternion<T>;

// Below this |w|^2 (rad^2) the series are exact to double precision: the first omitted terms
// are |w|^4/3840 (cos(x/2)) and |w|^4/3840 (sin(x/2)/x).
constexpr double kSmallAngleSq = 1e-8;

template <typename T>
Quat<T> Exp(const Vec3<T>& w) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const T theta_sq = w.squaredNorm();
  T real, imag_factor;
  if (theta_sq < T(kSmallAngleSq)) {
    // cos(x/2) = 1 - x^2/8 + ..., sin(x/2)/x = 1/2 - x^2/48 + ...
    real = T(1) - theta_sq / T(8);
    imag_factor = T(0.5) - theta_sq / T(48);
  } else {
    const T theta = sqrt(theta_sq);
    real = cos(theta / T(2));
    imag_factor = sin(theta / T(2)) / theta;
  }
  return Quat<T>(real, imag_factor * w.x(), imag_factor * w.y(), imag_factor * w.z());
}

template <typename T>
Vec3<T> Log(const Quat<T>& q_in) {
  using std::atan2;
  using std::sqrt;
  // q and -q are the same rotation; take the one with q_w >= 0 so |angle| <= pi.
  const T sign = q_in.w() < T(0) ? T(-1) : T(1);
  const T w = sign * q_in.w();
  const Vec3<T> v = sign * q_in.vec();
  const T n_sq = v.squaredNorm();
  if (n_sq < T(kSmallAngleSq)) {
    // 2 atan(n/w)/n = (2/w) (1 - n^2/(3 w^2) + ...)
    return (T(2) / w) * (T(1) - n_sq / (T(3) * w * w)) * v;
  }
  const T n = sqrt(n_sq);
  return (T(2) * atan2(n, w) / n) * v;
}

template <typename T>
Mat3<T> Hat(const Vec3<T>& w) {
  Mat3<T> m;
  m << T(0), -w.z(), w.y(), w.z(), T(0), -w.x(), -w.y(), w.x(), T(0);
  return m;
}

// Left Jacobian Jl(w) (see the header comment); series below kSmallAngleSq.
inline Eigen::Matrix3d LeftJacobian(const Eigen::Vector3d& w) {
  const double t_sq = w.squaredNorm();
  const Eigen::Matrix3d h = Hat<double>(w);
  if (t_sq < kSmallAngleSq) return Eigen::Matrix3d::Identity() + 0.5 * h + h * h / 6.0;
  const double t = std::sqrt(t_sq);
  return Eigen::Matrix3d::Identity() + (1.0 - std::cos(t)) / t_sq * h +
         (t - std::sin(t)) / (t_sq * t) * h * h;
}
inline Eigen::Matrix3d RightJacobian(const Eigen::Vector3d& w) { return LeftJacobian(-w); }

// Angle of the rotation a^-1 b in [0, pi], rad. atan2 of the half-angle sine and cosine is
// accurate at every angle (acos of a dot product loses half the digits near zero).
inline double Angle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  const Eigen::Quaterniond d = a.conjugate() * b;
  return 2.0 * std::atan2(d.vec().norm(), std::abs(d.w()));
}
inline double Angle(const Eigen::Quaterniond& q) { return Angle(Eigen::Quaterniond::Identity(), q); }

}  // namespace eurocalib::so3
