// The autodiff cost functions of groundtruth_residuals.h, instantiated here once rather than in
// every file that includes the header (each instantiation costs seconds of compile time).
#include "calib/solvers/groundtruth_residuals.h"

namespace eurocalib::solvers::groundtruth {

ceres::CostFunction* ImuStepGravity::Create(const imu::ImuStepResidual& step, double dt) {
  return new ceres::AutoDiffCostFunction<ImuStepGravity, 15, 4, 12, 4, 12, 4, 1>(
      new ImuStepGravity(step, dt));
}

ceres::CostFunction* TrackerPoseResidual::Create(double dt0, const OffsetWeights& w,
                                                 const Eigen::Vector3d& gyro, const Eigen::Vector3d& accel,
                                                 const Eigen::Vector3d& p, const Eigen::Quaterniond& q,
                                                 double g, double inv_sp, double inv_sr) {
  return new ceres::AutoDiffCostFunction<TrackerPoseResidual, 6, 4, 12, 4, 4, 3, 1, 1>(
      new TrackerPoseResidual(dt0, w, gyro, accel, p, q, g, inv_sp, inv_sr));
}

ceres::CostFunction* TrackerPositionResidual::Create(double dt0, const OffsetWeights& w,
                                                     const Eigen::Vector3d& gyro,
                                                     const Eigen::Vector3d& accel, const Eigen::Vector3d& p,
                                                     double g, double inv_sp) {
  return new ceres::AutoDiffCostFunction<TrackerPositionResidual, 3, 4, 12, 4, 3, 1, 1>(
      new TrackerPositionResidual(dt0, w, gyro, accel, p, g, inv_sp));
}

}  // namespace eurocalib::solvers::groundtruth
