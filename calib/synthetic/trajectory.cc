#include "calib/synthetic/trajectory.h"

#include <cmath>

namespace eurocalib::synthetic {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

Eigen::Quaterniond ExpSo3(const Eigen::Vector3d& theta) {
  const double a = theta.norm();
  if (a < 1e-12) {
    return Eigen::Quaterniond(1.0, 0.5 * theta.x(), 0.5 * theta.y(), 0.5 * theta.z()).normalized();
  }
  return Eigen::Quaterniond(Eigen::AngleAxisd(a, theta / a));
}

// J_r(theta) = I - (1 - cos a)/a^2 [theta]_x + (a - sin a)/a^3 [theta]_x^2, a = |theta|.
Eigen::Matrix3d RightJacobianSo3(const Eigen::Vector3d& theta) {
  const double a2 = theta.squaredNorm();
  const Eigen::Matrix3d K = Skew(theta);
  double c1, c2;
  if (a2 < 1e-10) {  // Taylor: 1/2 - a^2/24, 1/6 - a^2/120
    c1 = 0.5 - a2 / 24.0;
    c2 = 1.0 / 6.0 - a2 / 120.0;
  } else {
    const double a = std::sqrt(a2);
    c1 = (1.0 - std::cos(a)) / a2;
    c2 = (a - std::sin(a)) / (a2 * a);
  }
  return Eigen::Matrix3d::Identity() - c1 * K + c2 * K * K;
}

Rigid3d SinusoidTrajectory::Pose(double t) const {
  Eigen::Vector3d p = p0;
  for (const auto& term : position_terms) p += term.amplitude * std::sin(term.omega * t + term.phase);
  Eigen::Vector3d theta = Eigen::Vector3d::Zero();
  for (const auto& term : rotation_terms) theta += term.amplitude * std::sin(term.omega * t + term.phase);
  return Rigid3d(R0 * ExpSo3(theta), p);
}

BodyState SinusoidTrajectory::State(double t) const {
  BodyState s;
  Eigen::Vector3d p = p0;
  for (const auto& term : position_terms) {
    const double arg = term.omega * t + term.phase;
    const double sn = std::sin(arg), cs = std::cos(arg);
    p += term.amplitude * sn;
    s.velocity_world += term.amplitude * (term.omega * cs);
    s.acceleration_world -= term.amplitude * (term.omega * term.omega * sn);
  }
  Eigen::Vector3d theta = Eigen::Vector3d::Zero(), theta_dot = Eigen::Vector3d::Zero();
  for (const auto& term : rotation_terms) {
    const double arg = term.omega * t + term.phase;
    theta += term.amplitude * std::sin(arg);
    theta_dot += term.amplitude * (term.omega * std::cos(arg));
  }
  s.world_from_body = Rigid3d(R0 * ExpSo3(theta), p);
  s.angular_velocity_body = RightJacobianSo3(theta) * theta_dot;
  return s;
}

}  // namespace eurocalib::synthetic
