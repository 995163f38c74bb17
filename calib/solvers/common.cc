#include "calib/solvers/common.h"

namespace eurocalib::solvers {

void StageTimer::Begin(const std::string& name) {
  hooks_.CheckInterrupt();
  const auto now = std::chrono::steady_clock::now();
  if (!current_.stage.empty()) {
    seconds_.emplace_back(current_.stage, std::chrono::duration<double>(now - start_).count());
    ++current_.stage_index;
  }
  start_ = now;
  current_.stage = name;
  current_.num_stages = num_stages_;
  current_.iteration = -1;
  current_.max_iterations = 0;
  current_.cost = 0.0;
  if (hooks_.progress) hooks_.progress(current_);
}

std::vector<std::pair<std::string, double>> StageTimer::Finish() {
  if (!current_.stage.empty()) {
    seconds_.emplace_back(current_.stage,
                          std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count());
    current_.stage.clear();
  }
  return seconds_;
}

namespace {

class HookCallback : public ceres::IterationCallback {
 public:
  HookCallback(const RunHooks& hooks, const Progress* stage, int max_iterations)
      : hooks_(hooks), stage_(stage), max_iterations_(max_iterations) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (hooks_.interrupted && hooks_.interrupted()) {
      stopped = true;
      return ceres::SOLVER_ABORT;
    }
    hooks_.ReportIteration(stage_, s.iteration, max_iterations_, s.cost);
    return ceres::SOLVER_CONTINUE;
  }
  bool stopped = false;

 private:
  const RunHooks& hooks_;
  const Progress* stage_;
  int max_iterations_;
};

}  // namespace

ceres::Solver::Summary SolveWithHooks(const ceres::Solver::Options& options, ceres::Problem* problem,
                                      const RunHooks& hooks, const Progress* stage) {
  hooks.CheckInterrupt();
  ceres::Solver::Options o = options;
  HookCallback cb(hooks, stage, options.max_num_iterations);
  o.callbacks.push_back(&cb);
  ceres::Solver::Summary summary;
  ceres::Solve(o, problem, &summary);
  if (cb.stopped) throw Interrupted();
  return summary;
}

}  // namespace eurocalib::solvers
