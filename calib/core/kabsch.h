// Rotation between two sets of matched vectors (Kabsch / orthogonal Procrustes), the one
// implementation used by every initialisation (camera-IMU rotation from angular rates, tracker
// rotation from angular rates, trajectory alignment).
//
//   FitRotation:            R = argmin sum_i |b_i - R a_i|^2
//   FitRotationWithOffset:  (R, c) = argmin sum_i |b_i - (R a_i + c)|^2
//                           (c = mean(b) - R mean(a), R from the centred vectors)
// With H = sum_i b_i a_i^T = U S V^T, R = U diag(1, 1, det(U V^T)) V^T: the sign flip keeps R a
// rotation when the best orthogonal fit is a reflection (noisy, nearly planar data).
#pragma once

#include <cstddef>
#include <stdexcept>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <Eigen/SVD>

namespace eurocalib {

inline Eigen::Matrix3d FitRotation(const std::vector<Eigen::Vector3d>& a,
                                   const std::vector<Eigen::Vector3d>& b) {
  if (a.size() != b.size() || a.empty())
    throw std::invalid_argument("FitRotation: need equal, non-empty sets");
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < a.size(); ++i) h += b[i] * a[i].transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

inline Eigen::Matrix3d FitRotationWithOffset(const std::vector<Eigen::Vector3d>& a,
                                             const std::vector<Eigen::Vector3d>& b, Eigen::Vector3d* offset) {
  if (a.size() != b.size() || a.empty())
    throw std::invalid_argument("FitRotationWithOffset: need equal, non-empty sets");
  Eigen::Vector3d ma = Eigen::Vector3d::Zero(), mb = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < a.size(); ++i) {
    ma += a[i];
    mb += b[i];
  }
  ma /= static_cast<double>(a.size());
  mb /= static_cast<double>(a.size());
  std::vector<Eigen::Vector3d> ac(a.size()), bc(b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ac[i] = a[i] - ma;
    bc[i] = b[i] - mb;
  }
  const Eigen::Matrix3d r = FitRotation(ac, bc);
  if (offset) *offset = mb - r * ma;
  return r;
}

}  // namespace eurocalib
