#include "calib/core/rigid3d.h"

#include <gtest/gtest.h>

namespace eurocalib {
namespace {

TEST(Rigid3d, InverseAndComposeRoundTrip) {
  const Rigid3d b_from_a(Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized())),
                         Eigen::Vector3d(0.1, -0.2, 0.3));
  const Eigen::Vector3d x_in_a(1.0, 2.0, -0.5);
  const Eigen::Vector3d x_in_b = b_from_a * x_in_a;
  EXPECT_LT((b_from_a.Inverse() * x_in_b - x_in_a).norm(), 1e-12);
  EXPECT_LT(((b_from_a * b_from_a.Inverse()).ToMatrix() - Eigen::Matrix4d::Identity()).norm(), 1e-12);
  EXPECT_LT((Rigid3d::FromMatrix(b_from_a.ToMatrix()).ToMatrix() - b_from_a.ToMatrix()).norm(), 1e-12);
}

}  // namespace
}  // namespace eurocalib
