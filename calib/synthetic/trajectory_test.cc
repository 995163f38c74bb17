#include "calib/synthetic/trajectory.h"

#include <gtest/gtest.h>

#include "calib/core/so3.h"
#include "calib/synthetic/random.h"

namespace eurocalib::synthetic {
namespace {

SinusoidTrajectory RandomTrajectory(std::uint64_t seed) {
  Rng rng(seed);
  SinusoidTrajectory tr;
  tr.p0 = Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal());
  tr.R0 = so3::Exp<double>(Eigen::Vector3d(rng.Normal(), rng.Normal(), rng.Normal()));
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
      const Eigen::Vector3d w_fd = so3::Log<double>(dq) / (2 * h);
      EXPECT_LT((s.velocity_world - v_fd).norm(), 1e-6 * (1 + v_fd.norm()));
      EXPECT_LT((s.acceleration_world - a_fd).norm(), 1e-3 * (1 + a_fd.norm()));
      EXPECT_LT((s.angular_velocity_body - w_fd).norm(), 1e-6 * (1 + w_fd.norm())) << "seed " << seed;
      EXPECT_LT(s.world_from_body.rotation.angularDistance(c.rotation), 1e-12);
    }
  }
}

}  // namespace
}  // namespace eurocalib::synthetic
