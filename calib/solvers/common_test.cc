#include "calib/solvers/common.h"

#include <ceres/autodiff_cost_function.h>
#include <gtest/gtest.h>

namespace eurocalib::solvers {
namespace {

// Rosenbrock: needs many iterations from (-1.2, 1), so a hook sees several.
struct Rosenbrock {
  template <typename T>
  bool operator()(const T* x, T* r) const {
    r[0] = T(10) * (x[1] - x[0] * x[0]);
    r[1] = T(1) - x[0];
    return true;
  }
};

struct Problem {
  double x[2] = {-1.2, 1.0};
  ceres::Problem problem;
  ceres::Solver::Options options;
  Problem() {
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Rosenbrock, 2, 2>(new Rosenbrock), nullptr, x);
    options.max_num_iterations = 100;
    options.logging_type = ceres::SILENT;
  }
};

TEST(SolveWithHooks, ReportsEveryIterationAndSolves) {
  Problem p;
  std::vector<Progress> seen;
  RunHooks hooks;
  hooks.progress = [&](const Progress& pr) { seen.push_back(pr); };
  Progress stage;
  stage.stage = "rosenbrock";
  const ceres::Solver::Summary s = SolveWithHooks(p.options, &p.problem, hooks, &stage);
  EXPECT_NEAR(p.x[0], 1.0, 1e-6);
  ASSERT_EQ(seen.size(), s.iterations.size());
  EXPECT_EQ(seen.back().stage, "rosenbrock");
  EXPECT_EQ(seen.back().max_iterations, 100);
}

TEST(SolveWithHooks, InterruptStopsTheSolveWithTheOneException) {
  Problem p;
  int calls = 0;
  RunHooks hooks;
  hooks.interrupted = [&] { return ++calls > 3; };
  EXPECT_THROW(SolveWithHooks(p.options, &p.problem, hooks), Interrupted);
  EXPECT_GT(calls, 3);
}

TEST(StageTimer, ChecksInterruptAndRecordsStagesInOrder) {
  bool stop = false;
  RunHooks hooks;
  hooks.interrupted = [&] { return stop; };
  std::vector<std::string> started;
  hooks.progress = [&](const Progress& pr) {
    started.push_back(pr.stage + "/" + std::to_string(pr.stage_index));
  };
  StageTimer timer(hooks, 2);
  timer.Begin("load");
  timer.Begin("solve");
  stop = true;
  EXPECT_THROW(timer.Begin("never"), Interrupted);
  const auto seconds = timer.Finish();
  ASSERT_EQ(seconds.size(), 2u);
  EXPECT_EQ(seconds[0].first, "load");
  EXPECT_EQ(seconds[1].first, "solve");
  EXPECT_EQ(started, (std::vector<std::string>{"load/0", "solve/1"}));
}

TEST(Trust, UsableOnlyWithoutProblems) {
  Trust t;
  t.Warn("a warning does not invalidate");
  EXPECT_TRUE(t.usable());
  t.Fail("T_BS rotation not observable");
  EXPECT_FALSE(t.usable());
}

}  // namespace
}  // namespace eurocalib::solvers
