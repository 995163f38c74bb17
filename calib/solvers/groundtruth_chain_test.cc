#include "calib/solvers/groundtruth_chain.h"

#include <array>
#include <memory>
#include <random>
#include <vector>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "calib/solvers/marginal.h"

namespace eurocalib::solvers::groundtruth {
namespace {

// A chain with the shape of the ground-truth problem: per state a unit quaternion (4, tangent 3)
// and 12 numbers, a 15-row step between consecutive states and a 6-row observation per state,
// both nonlinear in the rotation, and two global blocks (y: 3, enters the steps; z: 2, the
// observations).
struct Step {
  double dt;
  std::array<double, 9> meas;
  template <typename T>
  bool operator()(const T* q0, const T* s0, const T* q1, const T* s1, const T* y, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> a(q0), b(q1);
    const Eigen::Quaternion<T> d = a.conjugate() * b;
    const Eigen::Matrix<T, 3, 1> yb =
        a.conjugate() * Eigen::Map<const Eigen::Matrix<T, 3, 1>>(y);  // as gravity
    for (int i = 0; i < 3; ++i) {
      r[i] = s1[i] - s0[i] - T(dt) * s0[3 + i] - yb[i] * T(0.5) - T(meas[i]);
      r[3 + i] = s1[3 + i] - s0[3 + i] - (yb[i] - s0[9 + i]) * T(dt) - T(meas[3 + i]);
      r[6 + i] = T(2.0) * d.vec()[i] - T(dt) * (T(meas[6 + i]) - s0[6 + i]);
    }
    for (int i = 0; i < 6; ++i) r[9 + i] = (s1[6 + i] - s0[6 + i]) * T(10.0);
    return true;
  }
};

struct Observation {
  std::array<double, 3> p;
  Eigen::Quaterniond q;
  template <typename T>
  bool operator()(const T* qk, const T* s, const T* z, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> a(qk);
    const Eigen::Matrix<T, 3, 1> lever(z[0], z[1], T(0.0));
    const Eigen::Matrix<T, 3, 1> p = Eigen::Map<const Eigen::Matrix<T, 3, 1>>(s) + a * lever;
    const Eigen::Quaternion<T> e = q.cast<T>().conjugate() * a;
    for (int i = 0; i < 3; ++i) {
      r[i] = (p[i] - T(this->p[i])) * T(5.0);
      r[3 + i] = T(20.0) * e.vec()[i];
    }
    return true;
  }
};

struct Prior {
  template <typename T>
  bool operator()(const T* y, T* r) const {
    for (int i = 0; i < 3; ++i) r[i] = T(0.1) * (y[i] - T(0.1));
    return true;
  }
};

struct Values {
  std::vector<std::array<double, 4>> q;
  std::vector<std::array<double, 12>> s;
  std::array<double, 3> y{};
  std::array<double, 2> z{};
};

struct Chain {
  Values v;
  std::unique_ptr<ceres::Problem> problem;
  ScoreTimes times;
  std::vector<std::vector<double*>> states() {
    std::vector<std::vector<double*>> out;
    for (size_t k = 0; k < v.q.size(); ++k) out.push_back({v.q[k].data(), v.s[k].data()});
    return out;
  }
};

// The same data and start every call (seeded), `robust`: a Huber loss on the observations.
// The factorisation meets in the middle state: even and odd lengths are checked.
std::unique_ptr<Chain> MakeChain(bool robust, int num_states = 60) {
  const int kStates = num_states;
  auto c = std::make_unique<Chain>();
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  c->problem = std::make_unique<ceres::Problem>();
  c->v.q.resize(kStates);
  c->v.s.resize(kStates);
  for (int k = 0; k < kStates; ++k) {
    const Eigen::Quaterniond q = Eigen::Quaterniond(
        Eigen::AngleAxisd(0.05 * k + 0.1 * n01(rng), Eigen::Vector3d(0.3, 1, 0.2).normalized()));
    std::copy(q.coeffs().data(), q.coeffs().data() + 4, c->v.q[k].begin());
    for (double& x : c->v.s[k]) x = 0.1 * n01(rng);
  }
  c->v.y = {0.1, -0.2, 0.3};
  c->v.z = {0.05, -0.05};
  ceres::Manifold* quaternion = new ceres::EigenQuaternionManifold;
  for (int k = 0; k < kStates; ++k) {
    c->problem->AddParameterBlock(c->v.q[k].data(), 4,
                                  k == 0 ? quaternion : new ceres::EigenQuaternionManifold);
    c->problem->AddParameterBlock(c->v.s[k].data(), 12);
  }
  for (int k = 0; k + 1 < kStates; ++k) {
    Step step{0.05, {}};
    for (double& m : step.meas) m = 0.05 * n01(rng);
    c->problem->AddResidualBlock(new ceres::AutoDiffCostFunction<Step, 15, 4, 12, 4, 12, 3>(new Step(step)),
                                 nullptr, c->v.q[k].data(), c->v.s[k].data(), c->v.q[k + 1].data(),
                                 c->v.s[k + 1].data(), c->v.y.data());
    c->times.row_time_s.insert(c->times.row_time_s.end(), 15, 0.05 * k);
  }
  for (int k = 0; k < kStates; ++k) {
    Observation o{{0.01 * k + 0.01 * n01(rng), -0.02 * k + 0.01 * n01(rng), 0.01 * n01(rng)},
                  Eigen::Quaterniond(Eigen::AngleAxisd(0.05 * k, Eigen::Vector3d(0.3, 1, 0.2).normalized()))};
    if (k % 17 == 3) o.p[0] += 0.3;  // an outlier the robust loss discounts
    c->problem->AddResidualBlock(
        new ceres::AutoDiffCostFunction<Observation, 6, 4, 12, 2>(new Observation(o)),
        robust ? new ceres::HuberLoss(1.0) : nullptr, c->v.q[k].data(), c->v.s[k].data(), c->v.z.data());
    c->times.row_time_s.insert(c->times.row_time_s.end(), 6, 0.05 * k);
  }
  // A residual on a global alone (no state).
  c->problem->AddResidualBlock(new ceres::AutoDiffCostFunction<Prior, 3, 3>(new Prior), nullptr,
                               c->v.y.data());
  c->times.row_time_s.insert(c->times.row_time_s.end(), 3, 0.0);
  c->times.bin_s = 0.05;
  return c;
}

double MaxAbsDifference(const Values& a, const Values& b) {
  double d = 0.0;
  for (size_t k = 0; k < a.q.size(); ++k) {
    for (int i = 0; i < 4; ++i) d = std::max(d, std::abs(a.q[k][i] - b.q[k][i]));
    for (int i = 0; i < 12; ++i) d = std::max(d, std::abs(a.s[k][i] - b.s[k][i]));
  }
  for (int i = 0; i < 3; ++i) d = std::max(d, std::abs(a.y[i] - b.y[i]));
  for (int i = 0; i < 2; ++i) d = std::max(d, std::abs(a.z[i] - b.z[i]));
  return d;
}

// Parameters: the two minimisers stop at costs equal to 1e-10, and the toy's weakest direction (y,
// seen only through the rotating steps) is flat enough there to leave ~1e-5 between them.
constexpr double kSolutionTolerance = 1e-4;
constexpr double kMatrixTolerance = 1e-8;  // relative, information and middle term

TEST(GroundTruthChain, SolveReachesCeresMinimumWithAndWithoutRobustLoss) {
  for (const auto& [robust, num_states] : {std::pair{false, 60}, std::pair{true, 60}, std::pair{false, 61}}) {
    SCOPED_TRACE(num_states);
    auto ours = MakeChain(robust, num_states), ceres_chain = MakeChain(robust, num_states);
    ChainSolveOptions so;
    so.max_iterations = 100;
    so.function_tolerance = 1e-14;
    ChainSystem chain(ours->problem.get(), ours->states(), {ours->v.y.data(), ours->v.z.data()});
    const ChainSummary s = chain.Solve(so, RunHooks{}, nullptr);
    EXPECT_TRUE(s.converged) << s.message;
    EXPECT_FALSE(s.failed);
    ceres::Solver::Options co;
    co.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    co.max_num_iterations = 100;
    co.function_tolerance = 1e-14;
    co.gradient_tolerance = 1e-16;
    co.parameter_tolerance = 1e-14;
    ceres::Solver::Summary cs;
    ceres::Solve(co, ceres_chain->problem.get(), &cs);
    EXPECT_NEAR(s.final_cost, cs.final_cost, 1e-10 * cs.final_cost) << "robust " << robust;
    EXPECT_LT(s.final_cost, 0.5 * s.initial_cost);
    EXPECT_LT(MaxAbsDifference(ours->v, ceres_chain->v), kSolutionTolerance) << "robust " << robust;
  }
}

void ExpectMarginalEqualsReference(Chain* c, ChainSystem* chain, const std::vector<double*>& states) {
  for (const bool all : {true, false}) {  // interest: both globals, or z with y a nuisance
    std::vector<double*> nuisance = states, interest = {c->v.z.data()};
    if (all) {
      interest.insert(interest.begin(), c->v.y.data());
    } else {
      nuisance.push_back(c->v.y.data());
    }
    const MarginalInformation ours = chain->Marginal(interest, &c->times);
    const MarginalInformation ref = Marginalise(c->problem.get(), nuisance, interest, 1, nullptr, &c->times);
    ASSERT_TRUE(ours.nuisance_determined);
    ASSERT_EQ(ours.S.rows(), ref.S.rows());
    EXPECT_LT((ours.S - ref.S).norm(), kMatrixTolerance * ref.S.norm()) << "all " << all;
    EXPECT_LT((ours.M - ref.M).norm(), kMatrixTolerance * ref.M.norm()) << "all " << all;
    EXPECT_LT((ours.gradient - ref.gradient).norm(), kMatrixTolerance * (1.0 + ref.gradient.norm()));
    EXPECT_LT((ours.residuals - ref.residuals).norm(), kMatrixTolerance * ref.residuals.norm());
    EXPECT_EQ(ours.bandwidth_bins, ref.bandwidth_bins);
    EXPECT_EQ(ours.columns, ref.columns);
  }
}

TEST(GroundTruthChain, MarginalEqualsMarginaliseOverTheStatesAndTheOtherGlobals) {
  for (const int num_states : {60, 61}) {
    SCOPED_TRACE(num_states);
    auto c = MakeChain(false, num_states);
    ChainSolveOptions so;
    so.max_iterations = 100;
    ChainSystem chain(c->problem.get(), c->states(), {c->v.y.data(), c->v.z.data()});
    chain.Solve(so, RunHooks{}, nullptr);
    std::vector<double*> states;
    for (const auto& s : c->states()) states.insert(states.end(), s.begin(), s.end());
    ExpectMarginalEqualsReference(c.get(), &chain, states);
  }
}

}  // namespace
}  // namespace eurocalib::solvers::groundtruth
