// Jet-safe SO(3) maps on unit quaternions (Hamilton, Eigen storage xyzw), so that Ceres can
// differentiate through them.
//
//   Exp(w) = [cos(|w|/2), sin(|w|/2) w/|w|]    (w: rotation vector, rad)
//   Log(q) = 2 atan2(|v|, qw) v/|v|             (v = q.vec(), after flipping to qw >= 0)
//
// Near the identity both use Taylor series in |w|^2 (or |v|^2): the square root is never taken
// at zero, so value and derivatives stay finite when w = 0, where autodiff would otherwise see
// d sqrt(x)/dx = inf.
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace eurocalib::spline {

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Quat = Eigen::Quaternion<T>;

// Below this |w|^2 (rad^2) the series are exact to double precision:
// the first omitted terms are |w|^4/3840 (cos) and |w|^4/3840 (sinc).
constexpr double kSmallAngleSq = 1e-8;

template <typename T>
Quat<T> ExpSO3(const Vec3<T>& w) {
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
Vec3<T> LogSO3(const Quat<T>& q_in) {
  using std::atan2;
  using std::sqrt;
  // q and -q are the same rotation; take the one with qw >= 0 so |angle| <= pi.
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

// [w]x, so that Hat(w) * x = w.cross(x).
template <typename T>
Eigen::Matrix<T, 3, 3> Hat(const Vec3<T>& w) {
  Eigen::Matrix<T, 3, 3> m;
  m << T(0), -w.z(), w.y(), w.z(), T(0), -w.x(), -w.y(), w.x(), T(0);
  return m;
}

}  // namespace eurocalib::spline
