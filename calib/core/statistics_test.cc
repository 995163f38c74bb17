#include "calib/core/statistics.h"

#include <random>

#include <gtest/gtest.h>

namespace eurocalib::stats {
namespace {

TEST(Statistics, EmptyInputIsNaN) {
  EXPECT_TRUE(std::isnan(Median({})));
  EXPECT_TRUE(std::isnan(Percentile({}, 95)));
  EXPECT_TRUE(std::isnan(Percentile({NAN, INFINITY}, 50)));
  EXPECT_TRUE(std::isnan(MadSigma({})));
  EXPECT_TRUE(std::isnan(Rms({})));
}

TEST(Statistics, MatchesNumpyDefinitions) {
  // numpy.median([3, 1, 2]) = 2; numpy.median([4, 1, 3, 2]) = 2.5
  EXPECT_DOUBLE_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(Median({4, 1, 3, 2}), 2.5);
  // numpy.percentile([1, 2, 3, 4, 10], 95) = 8.8; at 0 and 100 the extremes.
  EXPECT_NEAR(Percentile({10, 1, 3, 2, 4}, 95), 8.8, 1e-12);
  EXPECT_DOUBLE_EQ(Percentile({10, 1, 3, 2, 4}, 0), 1.0);
  EXPECT_DOUBLE_EQ(Percentile({10, 1, 3, 2, 4}, 100), 10.0);
  EXPECT_DOUBLE_EQ(Percentile({7}, 30), 7.0);
  // Non-finite values are ignored.
  EXPECT_DOUBLE_EQ(Median({NAN, 1, 2, 3}), 2.0);
  EXPECT_DOUBLE_EQ(Rms({3, 4}), std::sqrt(12.5));
}

TEST(Statistics, MadSigmaEstimatesNormalSigmaDespiteOutliers) {
  std::mt19937 rng(4);
  std::normal_distribution<double> g(5.0, 2.0);
  std::vector<double> v(20000);
  for (double& x : v) x = g(rng);
  for (int i = 0; i < 1000; ++i) v[i] = 1e6;  // 5 % gross outliers
  EXPECT_NEAR(MadSigma(v), 2.0, 0.15);
  std::vector<double> centred(v.size());
  for (size_t i = 0; i < v.size(); ++i) centred[i] = i < 1000 ? 1e6 : v[i] - 5.0;
  EXPECT_NEAR(ZeroMadSigma(centred), 2.0, 0.15);
}

}  // namespace
}  // namespace eurocalib::stats
