// The ground-truth residuals with hand-written Jacobians against their autodiff twins, in the
// tangent spaces the solver uses (Ceres applies the blocks' manifolds): states far from the
// identity and from each other, biases, offsets and a |g| change nonzero.
#include "calib/solvers/groundtruth_residuals.h"

#include <array>
#include <random>

#include <gtest/gtest.h>

#include <ceres/ceres.h>

#include "calib/core/constants.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/imu/imu_residuals.h"

namespace eurocalib::solvers {
namespace {

using Eigen::Quaterniond;
using Eigen::Vector3d;

// Round-off of two evaluation orders of the same expressions, relative to the largest entry.
constexpr double kMaxRelativeJacobianDifference = 1e-9;

struct Blocks {
  std::array<double, 4> q0, q1, qg, qbs;
  std::array<double, 12> s0, s1;
  std::array<double, 3> t_bs;
  double dg = 0.02, oa = 0.004, ob = -3e-5;
};

void SetQuaternion(const Quaterniond& q, std::array<double, 4>* out) {
  std::copy(q.coeffs().data(), q.coeffs().data() + 4, out->begin());
}

// Both cost functions on the same blocks (rotations on the solver's manifolds); expects the same
// residuals and tangent Jacobians.
void ExpectSameResidualAndJacobian(ceres::CostFunction* autodiff, ceres::CostFunction* analytic,
                                   const std::vector<double*>& blocks, Blocks* b, const std::string& what) {
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem p(po);
  ceres::Manifold* rotation = NewRotationManifold();
  for (double* x : {b->q0.data(), b->q1.data(), b->qbs.data()}) {
    if (std::find(blocks.begin(), blocks.end(), x) != blocks.end()) p.AddParameterBlock(x, 4, rotation);
  }
  p.AddParameterBlock(b->qg.data(), 4, NewGravityManifold());
  p.AddResidualBlock(autodiff, nullptr, blocks);
  p.AddResidualBlock(analytic, nullptr, blocks);
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = blocks;
  std::vector<double> r;
  ceres::CRSMatrix crs;
  p.Evaluate(eo, nullptr, &r, nullptr, &crs);
  const int m = autodiff->num_residuals();
  ASSERT_EQ(crs.num_rows, 2 * m);
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
  for (int i = 0; i < crs.num_rows; ++i)
    for (int k = crs.rows[i]; k < crs.rows[i + 1]; ++k) J(i, crs.cols[k]) = crs.values[k];
  const double scale = J.topRows(m).cwiseAbs().maxCoeff();
  EXPECT_LT((J.topRows(m) - J.bottomRows(m)).cwiseAbs().maxCoeff() / scale, kMaxRelativeJacobianDifference)
      << what;
  for (int i = 0; i < m; ++i) EXPECT_NEAR(r[i], r[m + i], 1e-12 * std::max(1.0, std::abs(r[i]))) << what;
}

TEST(GroundTruthResiduals, AnalyticImuStepJacobiansMatchAutodiff) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  auto vec = [&](double s) { return Vector3d(s * n(rng), s * n(rng), s * n(rng)); };
  io::ImuNoise noise;
  noise.gyroscope_noise_density = 1.7e-4;
  noise.gyroscope_random_walk = 1.9e-5;
  noise.accelerometer_noise_density = 2.0e-3;
  noise.accelerometer_random_walk = 3.0e-3;
  for (int trial = 0; trial < 5; ++trial) {
    const double dt = 0.005, g0 = kDefaultGravityMagnitude;
    const Vector3d w0 = vec(2.0), w1 = w0 + vec(0.1), f0 = vec(3.0) + Vector3d(0, 0, 9.8), f1 = f0 + vec(0.2);
    const imu::ImuStepResidual step(w0, w1, f0, f1, dt, g0, imu::ImuStepSqrtInformation(noise, dt));
    Blocks b;
    const Quaterniond r0 = so3::Exp<double>(vec(1.5));
    SetQuaternion(r0, &b.q0);
    SetQuaternion(r0 * so3::Exp<double>(0.5 * (w0 + w1) * dt + vec(1e-3)), &b.q1);
    SetQuaternion(so3::Exp<double>(Vector3d(0.1 * n(rng), 0.1 * n(rng), 0.0)), &b.qg);
    for (int c = 0; c < 12; ++c) {
      b.s0[c] = 0.3 * n(rng);
      b.s1[c] = b.s0[c] + 0.01 * n(rng);
    }
    ExpectSameResidualAndJacobian(
        groundtruth::ImuStepGravity::Create(step, dt),
        new groundtruth::ImuStepGravityAnalytic(step, 0.5 * (w0 + w1), 0.5 * (f0 + f1), dt, g0),
        {b.q0.data(), b.s0.data(), b.q1.data(), b.s1.data(), b.qg.data(), &b.dg}, &b,
        "trial " + std::to_string(trial));
  }
}

// The tracker residuals propagate the state by tau (a fraction of a sample, plus the offset):
// tau and the rates large enough here that every term of the derivation counts.
TEST(GroundTruthResiduals, AnalyticTrackerJacobiansMatchAutodiff) {
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  auto vec = [&](double s) { return Vector3d(s * n(rng), s * n(rng), s * n(rng)); };
  for (int trial = 0; trial < 5; ++trial) {
    Blocks b;
    const Vector3d gyro = vec(2.0), accel = vec(3.0) + Vector3d(0, 0, 9.8);
    const Quaterniond r_k = so3::Exp<double>(vec(1.5)), r_bs = so3::Exp<double>(vec(1.0));
    SetQuaternion(r_k, &b.q0);
    SetQuaternion(r_bs, &b.qbs);
    SetQuaternion(so3::Exp<double>(Vector3d(0.1 * n(rng), 0.1 * n(rng), 0.0)), &b.qg);
    for (int c = 0; c < 12; ++c) b.s0[c] = 0.3 * n(rng);
    const Vector3d t = vec(0.1);
    std::copy(t.data(), t.data() + 3, b.t_bs.begin());
    groundtruth::TrackerSample c;
    c.wa = 1.0;
    c.wb = 40.0 * n(rng);
    c.dt0 = 0.002 + 0.001 * n(rng);
    c.gyro = gyro;
    c.accel = accel;
    // The measured pose near the propagated one, so that the rotation residual is small but not 0.
    c.p = vec(0.5);
    c.q = r_k * so3::Exp<double>(gyro * c.dt0) * r_bs * so3::Exp<double>(vec(0.02));
    c.g = kDefaultGravityMagnitude;
    c.inv_sp = 1e3;
    c.inv_sr = 200.0;
    const std::string what = "trial " + std::to_string(trial);
    ExpectSameResidualAndJacobian(
        new ceres::AutoDiffCostFunction<groundtruth::TrackerPoseResidual, 6, 4, 12, 4, 4, 3, 1, 1>(
            new groundtruth::TrackerPoseResidual(c)),
        groundtruth::TrackerPoseResidual::Create(c),
        {b.q0.data(), b.s0.data(), b.qg.data(), b.qbs.data(), b.t_bs.data(), &b.oa, &b.ob}, &b,
        "pose " + what);
    ExpectSameResidualAndJacobian(
        new ceres::AutoDiffCostFunction<groundtruth::TrackerPositionResidual, 3, 4, 12, 4, 3, 1, 1>(
            new groundtruth::TrackerPositionResidual(c)),
        groundtruth::TrackerPositionResidual::Create(c),
        {b.q0.data(), b.s0.data(), b.qg.data(), b.t_bs.data(), &b.oa, &b.ob}, &b, "position " + what);
  }
}

}  // namespace
}  // namespace eurocalib::solvers
