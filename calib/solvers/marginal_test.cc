#include "calib/solvers/marginal.h"

#include <cmath>
#include <random>
#include <vector>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

namespace eurocalib::solvers {
namespace {

// r_k = (y_k - c_{j(k)} - theta x_k) / sigma: a level c_j per block of kBlock samples
// (nuisance, local in time as spline knots are: 0.2 s) and one slope theta (interest).
struct LineResidual {
  double x, y, inv_sigma;
  template <typename T>
  bool operator()(const T* c, const T* theta, T* r) const {
    r[0] = (T(y) - c[0] - theta[0] * T(x)) * T(inv_sigma);
    return true;
  }
};

constexpr int kSamples = 4000, kBlock = 40;
constexpr double kDt = 0.005, kSigma = 1.0;

// One draw: errors e_k = a e_{k-1} + sqrt(1 - a^2) sigma n_k (stationary sigma, AR(1) in time),
// x_k a slow sinusoid. Returns theta's estimate and the stated stds (white, sandwich).
struct Draw {
  double error = 0.0, std_white = 0.0, std_sandwich = 0.0;
  int bandwidth = 0;
};

Draw SolveOnce(double a, std::mt19937* rng, int num_threads = 1) {
  std::normal_distribution<double> n01;
  std::vector<double> c(kSamples / kBlock, 0.0);
  double theta = 0.0;
  const double theta_true = 0.7;
  ceres::Problem problem;
  ScoreTimes times;
  times.bin_s = kDt;
  times.min_bandwidth_s = 4 * kBlock * kDt;
  double e = kSigma * n01(*rng);
  for (int k = 0; k < kSamples; ++k) {
    if (k > 0) e = a * e + std::sqrt(1 - a * a) * kSigma * n01(*rng);
    const double t = k * kDt;
    const double x = std::sin(2 * M_PI * 0.9 * t) + 0.5 * std::sin(2 * M_PI * 2.3 * t + 1.0);
    const double level = std::cos(0.3 * (k / kBlock));  // constant over a block
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<LineResidual, 1, 1, 1>(
                                 new LineResidual{x, level + theta_true * x + e, 1.0 / kSigma}),
                             nullptr, &c[k / kBlock], &theta);
    times.row_time_s.push_back(t);
  }
  ceres::Solver::Options o;
  o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  o.logging_type = ceres::SILENT;
  o.function_tolerance = o.gradient_tolerance = o.parameter_tolerance = 1e-15;
  ceres::Solver::Summary summary;
  ceres::Solve(o, &problem, &summary);
  std::vector<double*> nuisance;
  for (double& v : c) nuisance.push_back(&v);
  const MarginalInformation m = Marginalise(&problem, nuisance, {&theta}, num_threads, nullptr, &times);
  Draw d;
  d.error = theta - theta_true;
  d.std_white = std::sqrt(InverseInformation(m.S)(0, 0));
  d.std_sandwich = std::sqrt(SandwichCovariance(m.S, m.M)(0, 0));
  d.bandwidth = m.bandwidth_bins;
  return d;
}

struct Summary {
  double error_rms = 0.0, std_white = 0.0, std_sandwich = 0.0;
};

Summary MonteCarlo(double a, int draws, unsigned seed) {
  std::mt19937 rng(seed);
  Summary s;
  for (int i = 0; i < draws; ++i) {
    const Draw d = SolveOnce(a, &rng);
    s.error_rms += d.error * d.error;
    s.std_white += d.std_white * d.std_white;
    s.std_sandwich += d.std_sandwich * d.std_sandwich;
  }
  s.error_rms = std::sqrt(s.error_rms / draws);
  s.std_white = std::sqrt(s.std_white / draws);
  s.std_sandwich = std::sqrt(s.std_sandwich / draws);
  return s;
}

// With independent errors the sandwich agrees with the inverse information, and both with the
// spread of the estimates (a local nuisance per 40 samples removes part of each window's score:
// the bandwidth floor keeps that from biasing the sandwich).
TEST(Marginal, SandwichEqualsTheInformationForWhiteResiduals) {
  const Summary s = MonteCarlo(/*a=*/0.0, /*draws=*/150, 11);
  EXPECT_GE(s.std_sandwich, s.std_white);  // floored at the white covariance
  EXPECT_NEAR(s.std_sandwich / s.std_white, 1.0, /*max_ratio_error=*/0.1);
  EXPECT_NEAR(s.error_rms / s.std_white, 1.0, /*max_ratio_error=*/0.2);
}

// AR(1) errors with a = 0.8 (correlation time 22 ms at 5 ms samples, short against the 0.2 s
// nuisance blocks): the white std is about sqrt((1 + a) / (1 - a)) = 3 times too small; the
// sandwich states the spread.
TEST(Marginal, SandwichStatesTheSpreadOfTimeCorrelatedResiduals) {
  const Summary s = MonteCarlo(/*a=*/0.8, /*draws=*/150, 12);
  EXPECT_GT(s.error_rms / s.std_white, 2.0) << "the white std should be far too small here";
  EXPECT_NEAR(s.error_rms / s.std_sandwich, 1.0, /*max_ratio_error=*/0.25);
}

TEST(Marginal, TheSandwichDoesNotDependOnTheThreadCount) {
  std::mt19937 r1(5), r2(5);
  const Draw a = SolveOnce(0.8, &r1, 1), b = SolveOnce(0.8, &r2, 2);
  EXPECT_EQ(a.std_sandwich, b.std_sandwich);
  EXPECT_EQ(a.bandwidth, b.bandwidth);
}

TEST(Marginal, AtLeastIsAboveBothAndEqualsTheLargerWhenOrdered) {
  std::mt19937 rng(9);
  std::normal_distribution<double> n01;
  for (int trial = 0; trial < 20; ++trial) {
    Eigen::MatrixXd ga(4, 4), gb(4, 4);
    for (int i = 0; i < 16; ++i) ga(i / 4, i % 4) = n01(rng), gb(i / 4, i % 4) = n01(rng);
    const Eigen::MatrixXd A = ga * ga.transpose(),
                          B = gb * gb.transpose() + 0.1 * Eigen::MatrixXd::Identity(4, 4);
    const Eigen::MatrixXd X = AtLeast(A, B);
    const double scale = A.norm() + B.norm();
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(X - A).eigenvalues().minCoeff(), -1e-9 * scale);
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(X - B).eigenvalues().minCoeff(), -1e-9 * scale);
    // Ordered inputs: the larger comes back.
    EXPECT_LT((AtLeast(A + B, B) - (A + B)).norm(), 1e-9 * scale);
    EXPECT_LT((AtLeast(0.5 * B, B) - B).norm(), 1e-9 * scale);
  }
}

TEST(Marginal, IntegratedAutocorrelationOfAnAr1Stream) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  const int n = 200000;
  for (const double a : {0.0, 0.5, 0.8}) {
    Eigen::MatrixXd x(n, 2);
    Eigen::RowVector2d e(n01(rng), n01(rng));
    for (int k = 0; k < n; ++k) {
      e = a * e + std::sqrt(1 - a * a) * Eigen::RowVector2d(n01(rng), n01(rng));
      x.row(k) = e;
    }
    // sum_{|l|<=L} (1 - |l|/(L+1)) a^|l| (-> (1 + a) / (1 - a) for L >> 1 / (1 - a)).
    const int L = 40;
    double expected = 1.0;
    for (int l = 1; l <= L; ++l) expected += 2 * (1 - l / (L + 1.0)) * std::pow(a, l);
    EXPECT_NEAR(IntegratedAutocorrelation(x, L), expected, /*tolerance=*/0.06 * expected) << "a = " << a;
  }
}

// The score test's middle term at the one-step unrestricted fit (marginal.h). The line problem
// is linear, so one Gauss-Newton step from theta held at 0 is the free solution itself: M there
// must be M of the free fit; at the restricted fit the misfit theta x (smooth in time) makes M
// several times larger, which is what costs the robust score test its power.
TEST(Marginal, MiddleTermAtTheOneStepFitIsTheUnrestrictedOne) {
  std::mt19937 rng(17);
  std::normal_distribution<double> n01;
  const int blocks = kSamples / kBlock;
  std::vector<double> c(blocks, 0.0), y(kSamples), x(kSamples);
  ScoreTimes times;
  times.bin_s = kDt;
  times.min_bandwidth_s = 4 * kBlock * kDt;
  double e = n01(rng);
  for (int k = 0; k < kSamples; ++k) {
    if (k > 0) e = 0.8 * e + 0.6 * n01(rng);
    const double t = k * kDt;
    x[k] = std::sin(2 * M_PI * 0.9 * t) + 0.5 * std::sin(2 * M_PI * 2.3 * t + 1.0);
    y[k] = std::cos(0.3 * (k / kBlock)) + 0.7 * x[k] + e;
    times.row_time_s.push_back(t);
  }
  auto fit = [&](double* theta, bool hold) {
    ceres::Problem problem;
    for (int k = 0; k < kSamples; ++k) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<LineResidual, 1, 1, 1>(new LineResidual{x[k], y[k], 1.0 / kSigma}),
          nullptr, &c[k / kBlock], theta);
    }
    if (hold) problem.SetParameterBlockConstant(theta);
    ceres::Solver::Options o;
    o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    o.logging_type = ceres::SILENT;
    o.function_tolerance = o.gradient_tolerance = o.parameter_tolerance = 1e-15;
    ceres::Solver::Summary summary;
    ceres::Solve(o, &problem, &summary);
    // Free again for the information (a constant block has no Jacobian columns).
    if (hold) problem.SetParameterBlockVariable(theta);
    std::vector<double*> nuisance;
    for (double& v : c) nuisance.push_back(&v);
    return Marginalise(&problem, nuisance, {theta}, 1, nullptr, &times);
  };
  double theta = 0.0;
  const MarginalInformation restricted = fit(&theta, /*hold=*/true);
  EXPECT_EQ((restricted.MiddleTermAt(Eigen::VectorXd::Zero(1)) - restricted.M).norm(), 0.0);
  const Eigen::VectorXd step = -restricted.S.ldlt().solve(restricted.gradient);
  int bandwidth = 0;
  const Eigen::MatrixXd one_step = restricted.MiddleTermAt(step, &bandwidth);
  const MarginalInformation free_fit = fit(&theta, /*hold=*/false);
  EXPECT_NEAR(theta, step[0], 1e-7);  // the solver's tolerance
  EXPECT_NEAR(one_step(0, 0), free_fit.M(0, 0), /*relative=*/1e-6 * free_fit.M(0, 0));
  EXPECT_EQ(bandwidth, free_fit.bandwidth_bins);
  std::cout << "M at the restricted fit " << restricted.M(0, 0) << " (bandwidth " << restricted.bandwidth_bins
            << " bins), at the one-step fit " << one_step(0, 0) << " (" << bandwidth << ")\n";
  EXPECT_GT(restricted.M(0, 0), 3.0 * free_fit.M(0, 0));  // 4.2 on this draw
}

}  // namespace
}  // namespace eurocalib::solvers
