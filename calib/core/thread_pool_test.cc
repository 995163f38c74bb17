#include "calib/core/thread_pool.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace eurocalib {
namespace {

// A job whose duration varies with its index, so that with several threads jobs finish out of
// order and the in-order hand-over is exercised.
int SlowSquare(int i) {
  std::this_thread::sleep_for(std::chrono::microseconds(((i * 7919) % 5) * 200));
  return i * i;
}

TEST(RunOrdered, ResultsArriveInJobOrderForAnyThreadCount) {
  for (int threads : {1, 2, 3, 8}) {
    std::vector<int> got;
    const bool done = RunOrdered<int>(
        50, threads, 4, [](int i, int) { return SlowSquare(i); },
        [&](int i, int&& r) {
          EXPECT_EQ(i, static_cast<int>(got.size()));
          got.push_back(r);
          return true;
        });
    EXPECT_TRUE(done);
    ASSERT_EQ(got.size(), 50u) << threads << " threads";
    for (int i = 0; i < 50; ++i) EXPECT_EQ(got[i], i * i);
  }
}

TEST(RunOrdered, AtMostWindowResultsWaitAndWorkerIndicesAreInRange) {
  const int threads = 3, window = 5;
  std::atomic<int> produced{0};
  int consumed = 0, max_waiting = 0;
  std::atomic<bool> bad_worker{false};
  RunOrdered<int>(
      60, threads, window,
      [&](int i, int w) {
        if (w < 0 || w >= threads) bad_worker = true;
        const int r = SlowSquare(i);
        ++produced;
        return r;
      },
      [&](int, int&&) {
        // Finished but not yet handed over, this one included.
        max_waiting = std::max(max_waiting, produced.load() - consumed);
        ++consumed;
        return true;
      });
  EXPECT_FALSE(bad_worker);
  EXPECT_LE(max_waiting, window);
}

TEST(RunOrdered, ConsumeReturningFalseStopsEarly) {
  std::atomic<int> started{0};
  int consumed = 0;
  const bool done = RunOrdered<int>(
      1000, 2, 4,
      [&](int i, int) {
        ++started;
        return i;
      },
      [&](int i, int&&) {
        ++consumed;
        return i < 4;
      });
  EXPECT_FALSE(done);
  EXPECT_EQ(consumed, 5);
  EXPECT_LT(started.load(), 20);  // the window keeps the workers close behind
}

TEST(RunOrdered, TheErrorOfTheFirstFailingJobIsRethrownAfterTheJobsBeforeIt) {
  for (int threads : {1, 2, 4}) {
    int consumed = 0;
    try {
      RunOrdered<int>(
          40, threads, 8,
          [](int i, int) {
            // Job 17 fails late, job 23 at once: 17 is still the one reported.
            if (i == 17) {
              std::this_thread::sleep_for(std::chrono::milliseconds(20));
              throw std::runtime_error("job 17");
            }
            if (i == 23) throw std::runtime_error("job 23");
            return i;
          },
          [&](int, int&&) {
            ++consumed;
            return true;
          });
      ADD_FAILURE() << "no exception";
    } catch (const std::runtime_error& e) {
      EXPECT_EQ(std::string(e.what()), "job 17");
    }
    EXPECT_EQ(consumed, 17) << threads << " threads";
  }
}

TEST(RunOrdered, AnExceptionFromConsumeJoinsTheWorkersAndLeaves) {
  EXPECT_THROW(RunOrdered<int>(
                   100, 3, 4, [](int i, int) { return SlowSquare(i); },
                   [](int i, int&&) -> bool {
                     if (i == 10) throw std::invalid_argument("stop");
                     return true;
                   }),
               std::invalid_argument);
}

TEST(RunOrdered, TheCallingThreadAsWorkerZeroRunsEveryWorkerZeroJobAndKeepsTheOrder) {
  const std::thread::id caller = std::this_thread::get_id();
  for (int threads : {1, 2, 3}) {
    std::vector<int> got;
    std::atomic<bool> zero_elsewhere{false}, other_here{false};
    std::atomic<int> on_caller{0};
    const bool done = RunOrdered<int>(
        40, threads, 4,
        [&](int i, int w) {
          const bool here = std::this_thread::get_id() == caller;
          if (w == 0 && !here) zero_elsewhere = true;
          if (w != 0 && here) other_here = true;
          if (here) ++on_caller;
          return SlowSquare(i);
        },
        [&](int i, int&& r) {
          EXPECT_EQ(i, static_cast<int>(got.size()));
          got.push_back(r);
          return true;
        },
        Caller::kWorks);
    EXPECT_TRUE(done);
    EXPECT_FALSE(zero_elsewhere) << threads << " threads";
    EXPECT_FALSE(other_here) << threads << " threads";
    // One thread: no worker is started, the calling thread runs every job.
    if (threads == 1) EXPECT_EQ(on_caller.load(), 40);
    ASSERT_EQ(got.size(), 40u);
    for (int i = 0; i < 40; ++i) EXPECT_EQ(got[i], i * i);
  }
}

TEST(RunOrdered, TheCallingThreadAsWorkerStillReportsTheFirstFailingJob) {
  for (int threads : {1, 2}) {
    int consumed = 0;
    try {
      RunOrdered<int>(
          30, threads, 4,
          [](int i, int) {
            if (i == 9) throw std::runtime_error("job 9");
            return SlowSquare(i);
          },
          [&](int, int&&) {
            ++consumed;
            return true;
          },
          Caller::kWorks);
      ADD_FAILURE() << "no exception";
    } catch (const std::runtime_error& e) {
      EXPECT_EQ(std::string(e.what()), "job 9");
    }
    EXPECT_EQ(consumed, 9) << threads << " threads";
  }
}

TEST(RunOrdered, NoJobsAndThreadResolution) {
  int calls = 0;
  EXPECT_TRUE(RunOrdered<int>(
      0, 4, 4, [](int i, int) { return i; }, [&](int, int&&) { return ++calls > 0; }));
  EXPECT_EQ(calls, 0);
  EXPECT_EQ(ResolveThreads(3, 10), 3);
  EXPECT_EQ(ResolveThreads(8, 2), 2);
  EXPECT_EQ(ResolveThreads(5, 0), 1);
  EXPECT_GE(ResolveThreads(0, 100), 1);
}

TEST(ParallelFor, EveryIndexOnceInRangesOfTheGivenSizeAndTheFirstErrorRethrown) {
  std::vector<int> seen(103, 0);
  std::atomic<int> short_ranges{0};
  ParallelFor(103, 10, [&](int begin, int end, int) {
    if (end - begin != 10) ++short_ranges;
    for (int i = begin; i < end; ++i) ++seen[i];
  });
  EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), 103);
  EXPECT_EQ(short_ranges.load(), 1);  // the last, 100..102
  ParallelFor(0, 4, [&](int, int, int) { ADD_FAILURE() << "no range of nothing"; });
  try {
    ParallelFor(40, 4, [](int begin, int, int) {
      if (begin >= 8) throw std::runtime_error("range " + std::to_string(begin));
    });
    ADD_FAILURE() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "range 8");
  }
}

}  // namespace
}  // namespace eurocalib
