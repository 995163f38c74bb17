// The autodiff cost functions of reprojection_cost.h, instantiated here once rather than in every
// file that includes the header.
#include "calib/camera/reprojection_cost.h"

namespace eurocalib {

ceres::CostFunction* TargetReprojectionCost::Create(CameraModelType type,
                                                    const Eigen::Vector3d& point_in_target,
                                                    const Eigen::Vector2d& uv) {
  return new ceres::AutoDiffCostFunction<TargetReprojectionCost, 2, kNumCameraParams, 6>(
      new TargetReprojectionCost(type, point_in_target, uv));
}

ceres::CostFunction* RigTargetReprojectionCost::Create(CameraModelType type,
                                                       const Eigen::Vector3d& point_in_target,
                                                       const Eigen::Vector2d& uv) {
  return new ceres::AutoDiffCostFunction<RigTargetReprojectionCost, 2, kNumCameraParams, 6, 4, 3>(
      new RigTargetReprojectionCost(type, point_in_target, uv));
}

}  // namespace eurocalib
