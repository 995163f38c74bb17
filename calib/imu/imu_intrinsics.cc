#include "calib/imu/imu_intrinsics.h"

#include <unsupported/Eigen/SpecialFunctions>

namespace eurocalib::imu {

double ChiSquareUpperTail(double statistic, int dof) {
  // P(chi^2_k > x) = Q(k/2, x/2), the regularised upper incomplete gamma function.
  return Eigen::numext::igammac(0.5 * dof, 0.5 * statistic);
}

}  // namespace eurocalib::imu
