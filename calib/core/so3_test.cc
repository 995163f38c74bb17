#include "calib/core/so3.h"

#include <random>

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include "calib/core/kabsch.h"
#include "calib/core/manifolds.h"

namespace eurocalib {
namespace {

std::vector<Eigen::Vector3d> RandomVectors(int n, double scale, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, scale);
  std::vector<Eigen::Vector3d> out(n);
  for (auto& v : out) v = Eigen::Vector3d(g(rng), g(rng), g(rng));
  return out;
}

TEST(So3, ExpLogRoundTripAtAllScales) {
  for (double scale : {1e-9, 1e-5, 1e-3, 0.1, 1.0, 2.5}) {
    for (const Eigen::Vector3d& w : RandomVectors(50, scale, 1)) {
      if (w.norm() >= M_PI) continue;
      const Eigen::Vector3d back = so3::Log<double>(so3::Exp<double>(w));
      EXPECT_LT((back - w).norm(), 1e-12 * std::max(1.0, w.norm())) << "scale " << scale;
      // Exp agrees with Eigen's angle-axis.
      const Eigen::Quaterniond ref(
          Eigen::AngleAxisd(w.norm(), w.norm() > 0 ? w.normalized() : Eigen::Vector3d::UnitX()));
      EXPECT_LT(so3::Angle(so3::Exp<double>(w), ref), 1e-12);
    }
  }
}

TEST(So3, LogTakesEitherSignAndStaysWithinPi) {
  const Eigen::Vector3d w(0.3, -2.0, 1.2);
  const Eigen::Quaterniond q = so3::Exp<double>(w);
  const Eigen::Quaterniond neg(-q.w(), -q.x(), -q.y(), -q.z());
  EXPECT_LT((so3::Log<double>(neg) - so3::Log<double>(q)).norm(), 1e-12);
  EXPECT_LE(so3::Log<double>(q).norm(), M_PI + 1e-12);
}

TEST(So3, JetDerivativesFiniteAtIdentity) {
  using J = ceres::Jet<double, 3>;
  const so3::Vec3<J> w(J(0.0, 0), J(0.0, 1), J(0.0, 2));
  const so3::Quat<J> q = so3::Exp<J>(w);
  const so3::Vec3<J> back = so3::Log<J>(q);
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(std::isfinite(back[i].a));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(back[i].v[k], i == k ? 1.0 : 0.0, 1e-12);
  }
}

TEST(So3, LeftAndRightJacobiansMatchNumericDifferences) {
  const double h = 1e-6;
  for (const Eigen::Vector3d& w : RandomVectors(20, 1.0, 2)) {
    const Eigen::Matrix3d jl = so3::LeftJacobian(w), jr = so3::RightJacobian(w);
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d d = h * Eigen::Vector3d::Unit(k);
      // Exp(w + d) Exp(w)^-1 = Exp(Jl d),  Exp(w)^-1 Exp(w + d) = Exp(Jr d)
      const Eigen::Vector3d left =
          so3::Log<double>(so3::Exp<double>(w + d) * so3::Exp<double>(w).conjugate()) / h;
      const Eigen::Vector3d right =
          so3::Log<double>(so3::Exp<double>(w).conjugate() * so3::Exp<double>(w + d)) / h;
      EXPECT_LT((left - jl.col(k)).norm(), 1e-5);
      EXPECT_LT((right - jr.col(k)).norm(), 1e-5);
    }
  }
  EXPECT_LT((so3::LeftJacobian(Eigen::Vector3d(1e-6, 0, 0)) - Eigen::Matrix3d::Identity()).norm(), 1e-6);
}

TEST(So3, AngleIsAccurateForTinyRotations) {
  for (double angle : {1e-10, 1e-7, 1e-4, 0.5, 3.0}) {
    const Eigen::Quaterniond a = so3::Exp<double>(Eigen::Vector3d(0.2, 0.4, -0.1));
    const Eigen::Quaterniond b = a * so3::Exp<double>(Eigen::Vector3d(0, angle, 0));
    EXPECT_NEAR(so3::Angle(a, b), angle, 1e-12 * std::max(1.0, angle) + angle * 1e-9);
  }
}

TEST(Manifolds, RotationTangentIsALeftRotationVector) {
  ceres::Manifold* m = NewRotationManifold();
  const Eigen::Quaterniond q = so3::Exp<double>(Eigen::Vector3d(0.3, -0.2, 0.9));
  const Eigen::Vector3d d(0.01, 0.02, -0.03);
  Eigen::Quaterniond out;
  ASSERT_TRUE(m->Plus(q.coeffs().data(), d.data(), out.coeffs().data()));
  EXPECT_LT(so3::Angle(out, so3::Exp<double>(d) * q), 1e-14);
  EXPECT_NEAR(so3::Angle(q, out), d.norm(), 1e-14);
  Eigen::Vector3d back;
  ASSERT_TRUE(m->Minus(out.coeffs().data(), q.coeffs().data(), back.data()));
  EXPECT_LT((back - d).norm(), 1e-14);
  delete m;
}

TEST(Manifolds, GravityTangentTiltsWithoutChangingMagnitude) {
  ceres::Manifold* m = NewGravityManifold();
  const Eigen::Vector3d g_dir = Eigen::Vector3d(0.1, -0.2, -1.0).normalized();
  const Eigen::Quaterniond q = GravityBlockFromDirection(g_dir);
  EXPECT_LT((GravityInWorld(q.coeffs().data(), 9.8) - 9.8 * g_dir).norm(), 1e-12);
  const double d[2] = {0.003, -0.004};
  Eigen::Quaterniond out;
  ASSERT_TRUE(m->Plus(q.coeffs().data(), d, out.coeffs().data()));
  const Eigen::Vector3d g0 = GravityInWorld(q.coeffs().data(), 9.8),
                        g1 = GravityInWorld(out.coeffs().data(), 9.8);
  EXPECT_NEAR(g1.norm(), 9.8, 1e-12);
  EXPECT_NEAR(std::acos(g0.normalized().dot(g1.normalized())), 0.005, 1e-9);
  delete m;
}

TEST(Kabsch, RecoversRotationAndOffset) {
  const Eigen::Matrix3d r = so3::Exp<double>(Eigen::Vector3d(0.5, -1.0, 0.2)).toRotationMatrix();
  const Eigen::Vector3d c(0.1, 0.2, -0.3);
  const auto a = RandomVectors(30, 1.0, 3);
  std::vector<Eigen::Vector3d> b, bc;
  for (const auto& x : a) {
    b.push_back(r * x);
    bc.push_back(r * x + c);
  }
  EXPECT_LT((FitRotation(a, b) - r).norm(), 1e-12);
  Eigen::Vector3d c_fit;
  EXPECT_LT((FitRotationWithOffset(a, bc, &c_fit) - r).norm(), 1e-12);
  EXPECT_LT((c_fit - c).norm(), 1e-12);
  // A reflection is never returned.
  std::vector<Eigen::Vector3d> mirrored;
  for (const auto& x : a) mirrored.push_back(Eigen::Vector3d(x.x(), x.y(), -x.z()));
  EXPECT_GT(FitRotation(a, mirrored).determinant(), 0.0);
}

}  // namespace
}  // namespace eurocalib
