// The Ceres manifolds of every solver: one for rotations, one for gravity. Their tangents are
// stated, so a covariance read off a solve is in these units with no correction factor.
//
//   Rotation (quaternion block, Eigen storage x y z w):  q [+] d = Exp(d) * q
//     d is a rotation vector (rad) in the frame the rotation maps into (a left perturbation):
//     for b_R_a, d is in frame b. |d| is the angle turned. Minus: y [-] x = Log(y x^-1).
//   Gravity (quaternion block world_R_gravity):  g_W = world_R_gravity * (0, 0, -|g|)
//     q [+] (dx, dy) = q * Exp(dx, dy, 0): tilts the gravity axis by |d| rad, never spins it
//     about itself (2 degrees of freedom); the magnitude |g| is held by the caller.
#pragma once

#include <ceres/manifold.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/so3.h"

namespace eurocalib {

struct LeftQuaternionPlus {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(x);
    Eigen::Map<Eigen::Quaternion<T>> out(x_plus_delta);
    out = so3::Exp<T>(so3::Vec3<T>(delta[0], delta[1], delta[2])) * q;
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qy(y), qx(x);
    Eigen::Map<so3::Vec3<T>> out(y_minus_x);
    out = so3::Log<T>(qy * qx.conjugate());
    return true;
  }
};

struct GravityPlus {
  template <typename T>
  bool Plus(const T* x, const T* delta, T* x_plus_delta) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q(x);
    Eigen::Map<Eigen::Quaternion<T>> out(x_plus_delta);
    out = q * so3::Exp<T>(so3::Vec3<T>(delta[0], delta[1], T(0)));
    return true;
  }
  template <typename T>
  bool Minus(const T* y, const T* x, T* y_minus_x) const {
    const Eigen::Map<const Eigen::Quaternion<T>> qy(y), qx(x);
    const so3::Vec3<T> d = so3::Log<T>(qx.conjugate() * qy);
    y_minus_x[0] = d[0];
    y_minus_x[1] = d[1];
    return true;
  }
};

// A hand-written residual's Jacobian in a rotation block's tangent (the left perturbation above),
// J_tan, is handed to Ceres in the block's 4 ambient coordinates as J_tan P^+, with
// P = d(Exp(d) q)/dd at 0 = 1/2 [q_w I - [q_v]x; -q_v^T] (4 x 3, x y z w rows). P^T P = I/4 for a
// unit q, so P^+ = 4 P^T, and Ceres' product with P (PlusJacobian) gives back J_tan. Returns 4 P^T.
inline Eigen::Matrix<double, 3, 4> RotationTangentToAmbient(const Eigen::Quaterniond& q) {
  Eigen::Matrix<double, 3, 4> m;
  m.leftCols<3>() = 2.0 * (q.w() * Eigen::Matrix3d::Identity() + so3::Hat<double>(q.vec()));
  m.col(3) = -2.0 * q.vec();
  return m;
}

// The caller owns the returned manifold, or hands it to a ceres::Problem that does. Defined in
// manifolds.cc: the autodiff manifolds are instantiated there once, not in every includer.
ceres::Manifold* NewRotationManifold();
ceres::Manifold* NewGravityManifold();

// g_W from the gravity block (x y z w) and the fixed magnitude (m/s^2).
template <typename T>
so3::Vec3<T> GravityInWorld(const T* world_q_gravity, double magnitude) {
  const Eigen::Map<const Eigen::Quaternion<T>> q(world_q_gravity);
  return q * so3::Vec3<T>(T(0), T(0), T(-magnitude));
}

// d (q * (0, 0, -1)) / d (q_x, q_y, q_z, q_w): the gravity direction's exact derivative in the
// block's 4 coordinates, from Eigen's q * v = v + 2 q_w (q_v x v) + 2 q_v x (q_v x v). A
// hand-written residual's Jacobian d r / d g_W times this times |g| is its ambient Jacobian in the
// gravity block.
inline Eigen::Matrix<double, 3, 4> GravityDirectionJacobian(const Eigen::Quaterniond& q) {
  const Eigen::Vector3d v(0.0, 0.0, -1.0), u = q.vec();
  Eigen::Matrix<double, 3, 4> m;
  m.leftCols<3>() = -2.0 * q.w() * so3::Hat<double>(v) - 2.0 * so3::Hat<double>(u.cross(v)) -
                    2.0 * so3::Hat<double>(u) * so3::Hat<double>(v);
  m.col(3) = 2.0 * u.cross(v);
  return m;
}

// The gravity block whose g_W points along `gravity_in_world` (any length > 0): the shortest
// rotation taking -z to that direction.
// (Out of line: FromTwoVectors instantiates Eigen's SVD, seconds of compile time per includer.)
Eigen::Quaterniond GravityBlockFromDirection(const Eigen::Vector3d& gravity_in_world);

}  // namespace eurocalib
