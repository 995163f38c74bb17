#include "calib/synthetic/trajectory.h"

#include <gtest/gtest.h>

#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {
namespace {

SinusoidTrajectory RandomTrajectory(std::uint64_t seed) {
  Rng rng(seed);
  SinusoidTrajectory tr;
  tr.p0 = Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
  tr.R0 = ExpSo3(Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()));
  for (int k = 0; k < 4; ++k) {
    tr.position_terms.push_back({Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()),
                                 rng.Uniform(0.5, 8.0), rng.Uniform(0, 6.28)});
    tr.rotation_terms.push_back({0.4 * Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()),
                                 rng.Uniform(0.5, 8.0), rng.Uniform(0, 6.28)});
  }
  return tr;
}

// The analytic derivatives against central differences of the pose (which the generator never
// uses): velocity, acceleration and body angular velocity, R^T dR/dt = [omega]_x.
TEST(Trajectory, AnalyticDerivativesMatchFiniteDifferences) {
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const SinusoidTrajectory tr = RandomTrajectory(seed);
    for (double t : {0.0, 0.37, 1.9, 7.3}) {
      const BodyState s = tr.State(t);
      const double h = 1e-5;
      const Rigid3d p = tr.Pose(t + h), m = tr.Pose(t - h), c = tr.Pose(t);
      const Eigen::Vector3d v_fd = (p.translation - m.translation) / (2 * h);
      const Eigen::Vector3d a_fd = (p.translation - 2 * c.translation + m.translation) / (h * h);
      const Eigen::Quaterniond dq = m.rotation.conjugate() * p.rotation;
      const Eigen::AngleAxisd aa(dq);
      const Eigen::Vector3d w_fd = aa.axis() * aa.angle() / (2 * h);
      EXPECT_LT((s.velocity_world - v_fd).norm(), 1e-6 * (1 + v_fd.norm()));
      EXPECT_LT((s.acceleration_world - a_fd).norm(), 1e-3 * (1 + a_fd.norm()));
      EXPECT_LT((s.angular_velocity_body - w_fd).norm(), 1e-6 * (1 + w_fd.norm())) << "seed " << seed;
      EXPECT_LT(s.world_from_body.rotation.angularDistance(c.rotation), 1e-12);
    }
  }
}

TEST(Trajectory, RightJacobianSmallAngleBranchIsContinuous) {
  const Eigen::Vector3d axis = Eigen::Vector3d(1, -2, 0.5).normalized();
  const Eigen::Matrix3d a = RightJacobianSo3(axis * 0.99e-5);
  const Eigen::Matrix3d b = RightJacobianSo3(axis * 1.01e-5);
  EXPECT_LT((a - b).norm(), 1e-6);
  EXPECT_LT((RightJacobianSo3(Eigen::Vector3d::Zero()) - Eigen::Matrix3d::Identity()).norm(), 1e-15);
}

}  // namespace
}  // namespace eurocalib::synthetic
