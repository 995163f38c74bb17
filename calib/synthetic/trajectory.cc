#include "calib/synthetic/trajectory.h"

#include <cmath>

#include "calib/core/so3.h"

namespace eurocalib::synthetic {

Rigid3d SinusoidTrajectory::Pose(double t) const {
  Eigen::Vector3d p = p0;
  for (const auto& term : position_terms) p += term.amplitude * std::sin(term.omega * t + term.phase);
  Eigen::Vector3d theta = Eigen::Vector3d::Zero();
  for (const auto& term : rotation_terms) theta += term.amplitude * std::sin(term.omega * t + term.phase);
  return Rigid3d(R0 * so3::Exp<double>(theta), p);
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
  s.world_from_body = Rigid3d(R0 * so3::Exp<double>(theta), p);
  s.angular_velocity_body = so3::RightJacobian(theta) * theta_dot;
  return s;
}

ImuKinematics SinusoidTrajectory::Kinematics(double t_s) const {
  const BodyState s = State(t_s);
  return {s.world_from_body.rotation, s.angular_velocity_body, s.acceleration_world};
}

}  // namespace eurocalib::synthetic
