#include "calib/core/manifolds.h"

#include <ceres/autodiff_manifold.h>

namespace eurocalib {

ceres::Manifold* NewRotationManifold() { return new ceres::AutoDiffManifold<LeftQuaternionPlus, 4, 3>(); }
ceres::Manifold* NewGravityManifold() { return new ceres::AutoDiffManifold<GravityPlus, 4, 2>(); }

Eigen::Quaterniond GravityBlockFromDirection(const Eigen::Vector3d& gravity_in_world) {
  return Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d(0, 0, -1), gravity_in_world.normalized());
}

}  // namespace eurocalib
