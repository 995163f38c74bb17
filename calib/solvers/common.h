// Plumbing every solver shares: how a long run is interrupted and reports progress, how one
// Ceres solve is run under those hooks, and how a result states whether it can be trusted.
//
// Interrupts: a solver polls `RunHooks::interrupted` between its stages and once per Ceres
// iteration; when it returns true the solver throws `Interrupted` (the only interrupt
// exception; the bindings translate it to KeyboardInterrupt in one place).
// Progress: `RunHooks::progress` receives a `Progress` at the start of each stage and after each
// Ceres iteration. It runs on the solver's thread, must be cheap, and never changes the result.
#pragma once

#include <chrono>
#include <functional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <ceres/iteration_callback.h>
#include <ceres/problem.h>
#include <ceres/solver.h>

namespace eurocalib::solvers {

struct Interrupted : std::runtime_error {
  Interrupted() : std::runtime_error("interrupted") {}
};

struct Progress {
  std::string stage;       // the stage running now, e.g. "trajectory solve"
  int stage_index = 0;     // 0-based position of the stage in the solver's plan
  int num_stages = 0;      // stages in the plan (0 when unknown)
  int iteration = -1;      // Ceres iteration within the stage's current solve; -1 at stage start
  int max_iterations = 0;  // that solve's iteration limit
  double cost = 0.0;       // Ceres cost after the iteration (0 at stage start)
};

struct RunHooks {
  std::function<bool()> interrupted;              // true: stop as soon as possible
  std::function<void(const Progress&)> progress;  // optional observer

  // Throws Interrupted when the interrupt hook says so.
  void CheckInterrupt() const {
    if (interrupted && interrupted()) throw Interrupted();
  }
  // Progress of `stage` (nullptr: none) at one of a solver's iterations.
  void ReportIteration(const Progress* stage, int iteration, int max_iterations, double cost) const {
    if (!progress || stage == nullptr) return;
    Progress p = *stage;
    p.iteration = iteration;
    p.max_iterations = max_iterations;
    p.cost = cost;
    progress(p);
  }
};

// Keeps the stage bookkeeping of one run: each Begin() checks the interrupt, reports progress,
// and records the wall time of the stage that ended, so a result can list where time went.
class StageTimer {
 public:
  StageTimer(const RunHooks& hooks, int num_stages) : hooks_(hooks), num_stages_(num_stages) {}
  void Begin(const std::string& name);
  // The plan grew during the run (a test decided on more stages): later progress reports
  // num_stages stages. Plans start with the stages certain to run, so a display never counts
  // stages that do not come.
  void Replan(int num_stages) { num_stages_ = num_stages; }
  // Closes the last stage; returns (stage name, seconds) in the order run.
  std::vector<std::pair<std::string, double>> Finish();
  const Progress& current() const { return current_; }

 private:
  const RunHooks& hooks_;
  int num_stages_ = 0;
  Progress current_;
  std::chrono::steady_clock::time_point start_{};
  std::vector<std::pair<std::string, double>> seconds_;
};

// ceres::Solve with the hooks: polls the interrupt after every iteration (throws Interrupted,
// leaving the problem at the last iterate) and reports the iteration as progress of `stage`
// (nullptr: no progress report).
ceres::Solver::Summary SolveWithHooks(const ceres::Solver::Options& options, ceres::Problem* problem,
                                      const RunHooks& hooks, const Progress* stage = nullptr);

// Whether a result can be trusted. `problems` are reasons the result must not be used (the
// command exits 1 and marks its files untrusted); `warnings` are findings a user should read
// that do not invalidate the result. Both are whole sentences naming the quantity and the fix.
struct Trust {
  std::vector<std::string> problems;
  std::vector<std::string> warnings;
  bool usable() const { return problems.empty(); }
  void Fail(std::string reason) { problems.push_back(std::move(reason)); }
  void Warn(std::string finding) { warnings.push_back(std::move(finding)); }
};

}  // namespace eurocalib::solvers
