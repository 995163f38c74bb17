// The one worker pool of the core: jobs 0..n-1 run on a few threads, their results are handed to
// the calling thread in job order. Used by detection over a camera stream and by the synthetic
// generator's rendering.
//
// Guarantees:
//   - consume(i, result) runs on the calling thread for i = 0, 1, 2, ... in order, so anything it
//     builds (a CSV, a progress count) is the same whatever the number of threads;
//   - at most `window` finished results wait for their turn (memory stays flat in n);
//   - consume returning false stops the run: no new job starts, the running ones finish and are
//     dropped, and RunOrdered returns false;
//   - an exception thrown by produce(i) is rethrown on the calling thread when job i's turn comes
//     (after consume of jobs 0..i-1), so which error is reported does not depend on scheduling;
//     an exception thrown by consume stops the workers and leaves RunOrdered;
//   - every worker is joined before RunOrdered returns or throws.
// produce(i, worker) gets the worker's index in [0, threads) for per-thread state (e.g. one
// detector per thread); it must be deterministic in i for results not to depend on the threads.
//
// With Caller::kWorks the calling thread is worker 0: threads - 1 workers are started, and the
// calling thread takes the next job itself whenever the one it hands over next is not finished
// (so one thread starts none). Jobs that must run on the calling thread (a Python hook can only
// stop a run from the thread that called it) know it by worker == 0; which jobs those are depends
// on scheduling, so only what does not change a result (progress, interrupt polls) may depend
// on it.
#pragma once

#include <algorithm>
#include <condition_variable>
#include <exception>
#include <functional>
#include <map>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

namespace eurocalib {

// Worker threads for a request: `requested` > 0 is used as given, 0 means all cores; never more
// than there are jobs, never fewer than one.
inline int ResolveThreads(int requested, int num_jobs) {
  const int all = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const int n = requested > 0 ? requested : all;
  return std::max(1, std::min(n, std::max(num_jobs, 1)));
}

enum class Caller {
  kWaits,  // the calling thread only hands the results over
  kWorks,  // the calling thread is worker 0 as well
};

template <typename Result>
bool RunOrdered(int num_jobs, int threads, int window,
                const std::function<Result(int job, int worker)>& produce,
                const std::function<bool(int job, Result&& result)>& consume,
                Caller caller = Caller::kWaits) {
  threads = ResolveThreads(threads, num_jobs);
  window = std::max(window, threads);
  struct Slot {
    Result result{};
    std::exception_ptr error;
  };
  std::mutex mu;
  std::condition_variable cv_done, cv_space;
  std::map<int, Slot> finished;
  int next_take = 0, next_emit = 0;
  bool stop = false;

  // Runs job i on this thread and files its result (mu not held).
  auto run = [&](int i, int w) {
    Slot s;
    try {
      s.result = produce(i, w);
    } catch (...) {
      s.error = std::current_exception();
    }
    std::lock_guard<std::mutex> lock(mu);
    finished.emplace(i, std::move(s));
    cv_done.notify_all();
  };
  auto worker = [&](int w) {
    for (;;) {
      int i;
      {
        std::unique_lock<std::mutex> lock(mu);
        if (stop || next_take >= num_jobs) return;
        i = next_take++;
        cv_space.wait(lock, [&] { return stop || i < next_emit + window; });
        if (stop) return;
      }
      run(i, w);
    }
  };
  auto halt = [&] {
    {
      std::lock_guard<std::mutex> lock(mu);
      stop = true;
    }
    cv_space.notify_all();
  };

  const int first_thread = caller == Caller::kWorks ? 1 : 0;
  std::vector<std::thread> pool;
  pool.reserve(threads);
  try {
    for (int w = first_thread; w < threads; ++w) pool.emplace_back(worker, w);
  } catch (...) {  // no thread could be started: stop the ones that were
    halt();
    for (auto& t : pool) t.join();
    throw;
  }
  bool completed = true;
  std::exception_ptr error;
  for (int i = 0; i < num_jobs && completed && !error; ++i) {
    Slot s;
    {
      std::unique_lock<std::mutex> lock(mu);
      // The calling thread as worker 0: while job i is not done, take the next job within the
      // window (job i itself when no worker has taken it).
      while (caller == Caller::kWorks && finished.count(i) == 0 && next_take < num_jobs &&
             next_take < i + window) {
        const int j = next_take++;
        lock.unlock();
        run(j, 0);
        lock.lock();
      }
      // Jobs are taken in order, so job i is running or done: it always arrives.
      cv_done.wait(lock, [&] { return finished.count(i) > 0; });
      s = std::move(finished[i]);
      finished.erase(i);
      next_emit = i + 1;
    }
    cv_space.notify_all();
    if (s.error) {
      error = s.error;
      break;
    }
    try {
      completed = consume(i, std::move(s.result));
    } catch (...) {
      error = std::current_exception();
    }
  }
  halt();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  return completed;
}

// run(begin, end, worker) over [0, n) in ranges of `per_job` indices on every core, the calling
// thread working too: for jobs that write their own places, so that the results do not depend on
// the number of threads. The error of the first failing range is rethrown (RunOrdered's rule).
inline void ParallelFor(int n, int per_job, const std::function<void(int begin, int end, int worker)>& run) {
  const int jobs = (n + per_job - 1) / per_job;
  RunOrdered<bool>(
      jobs, 0, jobs,
      [&](int job, int worker) {
        run(job * per_job, std::min(n, (job + 1) * per_job), worker);
        return true;
      },
      [](int, bool&&) { return true; }, Caller::kWorks);
}

}  // namespace eurocalib
