#include "calib/core/gaps.h"

#include <gtest/gtest.h>

namespace eurocalib {
namespace {

std::vector<TimestampNs> Regular(int n, TimestampNs period_ns, TimestampNs t0 = 1'400'000'000'000'000'000) {
  std::vector<TimestampNs> t(n);
  for (int i = 0; i < n; ++i) t[i] = t0 + i * period_ns;
  return t;
}

TEST(Gaps, RegularStreamWithLostSamplesHasNone) {
  std::vector<TimestampNs> t = Regular(1000, 5'000'000);  // 200 Hz
  t.erase(t.begin() + 100, t.begin() + 103);              // 3 samples lost: a 20 ms interval
  EXPECT_TRUE(FindGaps(t).empty());
}

TEST(Gaps, IntervalBeyondFivePeriodsIsAGapWithItsStartAndLength) {
  std::vector<TimestampNs> t = Regular(1000, 5'000'000);
  t.erase(t.begin() + 200, t.begin() + 600);  // 2.0 s lost after row 199
  const std::vector<Gap> g = FindGaps(t);
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].index, 199u);
  EXPECT_EQ(g[0].start_ns, t[199]);
  EXPECT_NEAR(g[0].length_s(), 2.005, 1e-12);
  // Just past and just within the threshold (5 periods = 25 ms).
  std::vector<TimestampNs> u = Regular(100, 5'000'000);
  for (std::size_t i = 51; i < u.size(); ++i) u[i] += 20'000'001;  // 25.000001 ms interval
  EXPECT_EQ(FindGaps(u).size(), 1u);
  for (std::size_t i = 51; i < u.size(); ++i) u[i] -= 2;
  EXPECT_TRUE(FindGaps(u).empty());
}

TEST(Gaps, HighRateStreamUsesTheFloor) {
  std::vector<TimestampNs> t = Regular(1000, 1'000'000);            // 1 kHz: 5 periods = 5 ms < 20 ms floor
  for (std::size_t i = 500; i < t.size(); ++i) t[i] += 10'000'000;  // an 11 ms interval
  EXPECT_TRUE(FindGaps(t).empty());
  EXPECT_DOUBLE_EQ(GapThreshold(0.001), kMinGapS);
}

TEST(Gaps, DegenerateStreamsHaveNone) {
  EXPECT_TRUE(FindGaps({}).empty());
  EXPECT_TRUE(FindGaps({5}).empty());
  EXPECT_TRUE(FindGaps({5, 5, 5}).empty());  // no positive interval
}

}  // namespace
}  // namespace eurocalib
