// Smooth body trajectories with analytic derivatives, for simulating sensors exactly.
//
// A SinusoidTrajectory is world_from_body(t) = (R(t), p(t)) with
//   p(t)     = p0 + sum_k a_k sin(w_k t + phi_k)
//   R(t)     = R0 * Exp(theta(t)),  theta(t) = sum_k b_k sin(w_k t + phi_k)
// so that, with J_r the right Jacobian of SO(3) (calib/core/so3.h),
//   v_world(t)     = sum_k a_k w_k cos(w_k t + phi_k)
//   a_world(t)     = -sum_k a_k w_k^2 sin(w_k t + phi_k)
//   omega_body(t)  = J_r(theta(t)) * dtheta/dt          (R^T dR/dt = [omega_body]_x)
// The IMU sees omega_body and the specific force R(t)^T (a_world(t) - g_world): no finite
// differences anywhere, so simulated IMU samples are exact up to the injected noise.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/rigid3d.h"

namespace eurocalib::synthetic {

// One sinusoidal term: amplitude * sin(omega * t + phase), t in seconds since the trajectory origin.
struct SinusoidTerm {
  Eigen::Vector3d amplitude = Eigen::Vector3d::Zero();  // m (position) or rad (rotation vector)
  double omega = 0.0;                                   // rad/s
  double phase = 0.0;                                   // rad
};

// Everything a sensor simulation needs at one instant.
struct BodyState {
  Rigid3d world_from_body;
  Eigen::Vector3d velocity_world = Eigen::Vector3d::Zero();         // m/s
  Eigen::Vector3d acceleration_world = Eigen::Vector3d::Zero();     // m/s^2
  Eigen::Vector3d angular_velocity_body = Eigen::Vector3d::Zero();  // rad/s, in the body frame
};

// What an IMU rigidly mounted at the body origin senses of the motion at one instant.
struct ImuKinematics {
  Eigen::Quaterniond world_from_body = Eigen::Quaterniond::Identity();
  Eigen::Vector3d angular_velocity_body = Eigen::Vector3d::Zero();  // rad/s, in the body frame
  Eigen::Vector3d acceleration_world = Eigen::Vector3d::Zero();     // m/s^2, of the body origin
};

// A truth trajectory as the IMU simulator reads it; t in seconds since the motion's origin.
class ImuMotion {
 public:
  virtual ~ImuMotion() = default;
  virtual ImuKinematics Kinematics(double t_s) const = 0;
};

struct SinusoidTrajectory : ImuMotion {
  Eigen::Vector3d p0 = Eigen::Vector3d::Zero();
  Eigen::Quaterniond R0 = Eigen::Quaterniond::Identity();
  std::vector<SinusoidTerm> position_terms;
  std::vector<SinusoidTerm> rotation_terms;  // rotation vector in the body frame, right of R0

  Rigid3d Pose(double t) const;  // world_from_body, cheaper than State()
  BodyState State(double t) const;
  ImuKinematics Kinematics(double t_s) const override;
};

}  // namespace eurocalib::synthetic
