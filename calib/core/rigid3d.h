// Rigid transforms named after the frames they connect (data_specs/conventions.md).
//
// A `Rigid3d b_from_a` maps a point expressed in frame a into frame b:
//   x_in_b = rotation * x_in_a + translation.
// EuRoC's T_BS of a sensor is `body_from_sensor`; Kalibr's T_cam_imu is `cam_from_body`.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace eurocalib {

struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit, Hamilton
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();         // metres

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& q, const Eigen::Vector3d& t) : rotation(q.normalized()), translation(t) {}

  static Rigid3d FromMatrix(const Eigen::Matrix4d& m) {
    return Rigid3d(Eigen::Quaterniond(m.topLeftCorner<3, 3>()), m.topRightCorner<3, 1>());
  }
  Eigen::Matrix4d ToMatrix() const {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    m.topLeftCorner<3, 3>() = rotation.toRotationMatrix();
    m.topRightCorner<3, 1>() = translation;
    return m;
  }
  Rigid3d Inverse() const {
    const Eigen::Quaterniond q_inv = rotation.conjugate();
    return Rigid3d(q_inv, -(q_inv * translation));
  }
  Eigen::Vector3d operator*(const Eigen::Vector3d& x) const { return rotation * x + translation; }
  // c_from_a = c_from_b * b_from_a
  Rigid3d operator*(const Rigid3d& b_from_a) const {
    return Rigid3d(rotation * b_from_a.rotation, rotation * b_from_a.translation + translation);
  }
};

// Angle of the rotation between two transforms, in degrees.
inline double RotationDifferenceDeg(const Rigid3d& a, const Rigid3d& b) {
  return a.rotation.angularDistance(b.rotation) * 180.0 / M_PI;
}

}  // namespace eurocalib
