#include "calib/spline/bspline.h"

#include <random>

#include <ceres/jet.h>
#include <gtest/gtest.h>

namespace eurocalib::spline {
namespace {

std::vector<Eigen::Quaterniond> RandomRotations(int n, double step_rad, std::mt19937* rng) {
  std::normal_distribution<double> g(0.0, step_rad);
  std::vector<Eigen::Quaterniond> q(n);
  q[0] = Eigen::Quaterniond::UnitRandom();
  for (int i = 1; i < n; ++i) {
    q[i] = q[i - 1] * so3::Exp<double>(Eigen::Vector3d(g(*rng), g(*rng), g(*rng)));
  }
  return q;
}

TEST(Basis, PartitionOfUnityAndCubicValues) {
  const auto m4 = BlendingMatrix<4>();
  const Eigen::Vector4d b0 = m4 * PowerBasis<4>(0.0, 0, 1.0);
  EXPECT_NEAR(b0[0], 1.0 / 6, 1e-15);
  EXPECT_NEAR(b0[1], 4.0 / 6, 1e-15);
  EXPECT_NEAR(b0[2], 1.0 / 6, 1e-15);
  EXPECT_NEAR(b0[3], 0.0, 1e-15);
  for (double u : {0.0, 0.3, 0.77, 1.0}) {
    EXPECT_NEAR((BlendingMatrix<5>() * PowerBasis<5>(u, 0, 1.0)).sum(), 1.0, 1e-14);
    EXPECT_NEAR((BlendingMatrix<6>() * PowerBasis<6>(u, 0, 1.0)).sum(), 1.0, 1e-14);
    EXPECT_NEAR((CumulativeBlendingMatrix<6>() * PowerBasis<6>(u, 0, 1.0))[0], 1.0, 1e-14);
  }
}

TEST(KnotGrid, LocateCoversTheEndPointAndRejectsOutside) {
  KnotGrid g{1.0, 0.1, 10};
  int i;
  double u;
  EXPECT_TRUE(g.Locate(1.0, 4, &i, &u));
  EXPECT_EQ(i, 0);
  EXPECT_TRUE(g.Locate(g.MaxTime(4), 4, &i, &u));
  EXPECT_EQ(i, 6);
  EXPECT_NEAR(u, 1.0, 1e-9);
  EXPECT_FALSE(g.Locate(0.999, 4, &i, &u));
  EXPECT_FALSE(g.Locate(g.MaxTime(4) + 1e-3, 4, &i, &u));
}

template <int N>
void CheckRdDerivatives() {
  std::mt19937 rng(N);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Vector3d> k(12);
  for (auto& v : k) v = Eigen::Vector3d(g(rng), g(rng), g(rng));
  const RdSpline<N, 3> s(0.5, 0.2, k);
  const double h = 1e-5;
  for (double t = s.MinTime() + 0.01; t < s.MaxTime() - 0.01; t += 0.037) {
    const Eigen::Vector3d v_num = (s.Evaluate(t + h) - s.Evaluate(t - h)) / (2 * h);
    const Eigen::Vector3d a_num = (s.Evaluate(t + h, 1) - s.Evaluate(t - h, 1)) / (2 * h);
    EXPECT_LT((s.Evaluate(t, 1) - v_num).norm(), 1e-6) << "N=" << N << " t=" << t;
    EXPECT_LT((s.Evaluate(t, 2) - a_num).norm(), 1e-5) << "N=" << N << " t=" << t;
  }
}

TEST(RdSpline, DerivativesMatchNumericDifferences) {
  CheckRdDerivatives<4>();
  CheckRdDerivatives<5>();
  CheckRdDerivatives<6>();
}

TEST(RdSpline, ReproducesALinearFunction) {
  // B-splines of any order reproduce polynomials of degree 1 from knots on the line.
  std::vector<Eigen::Vector3d> k;
  for (int i = 0; i < 10; ++i) k.emplace_back(2.0 * i, -1.0 * i, 0.5);
  const RdSpline<6, 3> s(0.0, 1.0, k);
  // Knot j is the Greville point t = j + ... ; the velocity must be constant (2, -1, 0).
  for (double t = 0.0; t <= s.MaxTime(); t += 0.31) {
    EXPECT_LT((s.Evaluate(t, 1) - Eigen::Vector3d(2, -1, 0)).norm(), 1e-12);
    EXPECT_LT(s.Evaluate(t, 2).norm(), 1e-12);
  }
}

template <int N>
void CheckSo3Derivatives() {
  std::mt19937 rng(10 + N);
  const So3Spline<N> s(-1.0, 0.1, RandomRotations(15, 0.3, &rng));
  const double h = 1e-6;
  for (double t = s.MinTime() + 0.01; t < s.MaxTime() - 0.01; t += 0.0173) {
    Eigen::Quaterniond q;
    Eigen::Vector3d w, a;
    s.Evaluate(t, &q, &w, &a);
    // w = Log(R(t-h)^T R(t+h)) / 2h, in the body frame.
    const Eigen::Vector3d w_num =
        so3::Log<double>(s.Rotation(t - h).conjugate() * s.Rotation(t + h)) / (2 * h);
    EXPECT_LT((w - w_num).norm(), 1e-6 * std::max(1.0, w.norm())) << "N=" << N << " t=" << t;
    const Eigen::Vector3d a_num = (s.AngularVelocityBody(t + h) - s.AngularVelocityBody(t - h)) / (2 * h);
    EXPECT_LT((a - a_num).norm(), 1e-4 * std::max(1.0, a.norm())) << "N=" << N << " t=" << t;
  }
}

TEST(So3Spline, AngularVelocityAndAccelerationMatchNumericDifferences) {
  CheckSo3Derivatives<4>();
  CheckSo3Derivatives<5>();
  CheckSo3Derivatives<6>();
}

TEST(So3Spline, ConstantRateKnotsGiveConstantRate) {
  // Knots on a one-parameter subgroup: R_k = Exp(k dt w). The cumulative spline reproduces it.
  const Eigen::Vector3d w(0.3, -1.2, 0.7);
  const double dt = 0.05;
  std::vector<Eigen::Quaterniond> k;
  for (int i = 0; i < 10; ++i) k.push_back(so3::Exp<double>(Eigen::Vector3d(i * dt * w)));
  const So3Spline<4> s(0.0, dt, k);
  for (double t = 0.0; t < s.MaxTime(); t += 0.013) {
    Eigen::Vector3d wt, at;
    s.Evaluate(t, nullptr, &wt, &at);
    EXPECT_LT((wt - w).norm(), 1e-12);
    EXPECT_LT(at.norm(), 1e-10);
  }
}

TEST(So3Spline, JetTimeDerivativeEqualsAngularVelocity) {
  // A time shift enters the cost functions as a Jet; d R(t)/dt = R [w]x must come out of it.
  using J = ceres::Jet<double, 1>;
  std::mt19937 rng(3);
  const auto knots = RandomRotations(8, 0.4, &rng);
  std::vector<Eigen::Quaternion<J>> kj;
  for (const auto& q : knots) kj.push_back(q.cast<J>());
  KnotGrid grid{0.0, 0.1, 8};
  const J t(0.237, 0);
  int i;
  J u;
  ASSERT_TRUE(grid.Locate(t, 4, &i, &u));
  const J* p[4];
  for (int j = 0; j < 4; ++j) p[j] = kj[i + j].coeffs().data();
  so3::Quat<J> q;
  So3Segment<4>::Evaluate<J>(p, u, 1.0 / grid.dt, &q, nullptr, nullptr);
  const So3Spline<4> s(0.0, 0.1, knots);
  Eigen::Quaterniond qd;
  Eigen::Vector3d w;
  s.Evaluate(0.237, &qd, &w);
  const Eigen::Quaterniond dq_expected = qd * Eigen::Quaterniond(0.0, 0.5 * w.x(), 0.5 * w.y(), 0.5 * w.z());
  EXPECT_NEAR(q.w().v[0], dq_expected.w(), 1e-10);
  EXPECT_NEAR(q.x().v[0], dq_expected.x(), 1e-10);
  EXPECT_NEAR(q.y().v[0], dq_expected.y(), 1e-10);
  EXPECT_NEAR(q.z().v[0], dq_expected.z(), 1e-10);
}

// The O(N) knot Jacobians of a segment against a Jet over the knots' left perturbations
// Exp(e_k) R_k through Evaluate: both exact, so they agree to rounding (1e-10 rad per rad).
template <int N>
void CheckKnotJacobians(unsigned seed) {
  constexpr double kTolerance = 1e-10;
  using J = ceres::Jet<double, 3 * N>;
  std::mt19937 rng(seed);
  const std::vector<Eigen::Quaterniond> q = RandomRotations(N, 0.3, &rng);
  const double* knots[N];
  for (int j = 0; j < N; ++j) knots[j] = q[j].coeffs().data();
  Eigen::Quaternion<J> qj[N];
  const J* jknots[N];
  for (int j = 0; j < N; ++j) {
    so3::Vec3<J> e;
    for (int k = 0; k < 3; ++k) e[k] = J(0.0, 3 * j + k);
    qj[j] = so3::Exp<J>(e) * q[j].cast<J>();
    jknots[j] = qj[j].coeffs().data();
  }
  for (double u : {0.0, 0.37, 1.0}) {
    Eigen::Quaterniond r;
    Eigen::Vector3d w;
    Eigen::Matrix<double, 3, 3 * N> dr, dw;
    So3Segment<N>::EvaluateWithJacobians(knots, u, 50.0, &r, &w, &dr, &dw);
    Eigen::Quaternion<J> rj;
    so3::Vec3<J> wj;
    So3Segment<N>::template Evaluate<J>(jknots, J(u), 50.0, &rj, &wj, nullptr);
    // Left tangent of the Jet rotation: Log(R(e) R^T) to first order, = 2 vec(R(e) R^T).
    const Eigen::Quaternion<J> delta = rj * r.conjugate().cast<J>();
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(w[i], wj[i].a, 1e-12 * (1.0 + std::abs(w[i])));
      for (int c = 0; c < 3 * N; ++c) {
        EXPECT_NEAR(dr(i, c), 2.0 * delta.vec()[i].v[c], kTolerance)
            << "u " << u << " row " << i << " col " << c;
        EXPECT_NEAR(dw(i, c), wj[i].v[c], kTolerance * 50.0) << "u " << u << " row " << i << " col " << c;
      }
    }
    EXPECT_LT(so3::Angle(r, Eigen::Quaterniond(rj.w().a, rj.x().a, rj.y().a, rj.z().a)), 1e-14);
  }
}

TEST(So3Segment, KnotJacobiansMatchJets) {
  CheckKnotJacobians<4>(11);
  CheckKnotJacobians<6>(12);
}

}  // namespace
}  // namespace eurocalib::spline
