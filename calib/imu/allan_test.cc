#include "calib/imu/allan.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "calib/io/errors.h"

namespace eurocalib::imu {
namespace {

namespace fs = std::filesystem;

Eigen::MatrixXd WhiteNoise(int n, int channels, double sigma, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, sigma);
  Eigen::MatrixXd y(n, channels);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < channels; ++c) y(i, c) = normal(rng);
  return y;
}

// The definition with cluster averages: AVAR(m) = 1/(2 (n - 2m + 1)) sum_k (ybar_{k+m} - ybar_k)^2,
// ybar_k the mean of y[k, k+m). A different arithmetic path from the cumulative sums.
double DirectAdev(const Eigen::VectorXd& y, int m) {
  const int n = static_cast<int>(y.size());
  double s = 0.0;
  int terms = 0;
  for (int k = 0; k + 2 * m <= n; ++k) {
    const double a = y.segment(k, m).mean(), b = y.segment(k + m, m).mean();
    s += (b - a) * (b - a);
    ++terms;
  }
  return std::sqrt(s / (2.0 * terms));
}

TEST(Allan, ClusterSizesAreLogSpacedUniqueAndLeaveTheClusters) {
  const auto m = LogSpacedClusterSizes(100000, 10.0, 3);
  ASSERT_GT(m.size(), 40u);
  EXPECT_EQ(m.front(), 1);
  for (size_t i = 1; i < m.size(); ++i) EXPECT_GT(m[i], m[i - 1]);
  EXPECT_LE(m.back(), 100000 / 3);
  EXPECT_GT(m.back(), 100000 / 3 / 1.3);  // within one step (10^(1/10) = 1.26) of the limit
  EXPECT_THROW(LogSpacedClusterSizes(1000, 0.0, 3), std::invalid_argument);
  EXPECT_THROW(LogSpacedClusterSizes(1000, 10.0, 1), std::invalid_argument);
}

TEST(Allan, CumulativeSumsAgreeWithClusterAveragesToRounding) {
  Eigen::MatrixXd y = WhiteNoise(3000, 2, 1.0, 1);
  y.col(1).array() += 9.80655;  // a large constant (gravity) must not cost precision
  const std::vector<std::int64_t> m = {1, 2, 3, 7, 50, 333, 1000, 1500};
  const AllanDeviation a = OverlappingAllanDeviation(y, 0.005, m);
  for (size_t j = 0; j < m.size(); ++j) {
    for (int c = 0; c < 2; ++c) {
      const double direct = DirectAdev(y.col(c), static_cast<int>(m[j]));
      EXPECT_NEAR(a.adev(j, c) / direct, 1.0, /*max_relative_difference=*/1e-9) << "m " << m[j];
    }
    EXPECT_DOUBLE_EQ(a.tau_s[j], m[j] * 0.005);
    EXPECT_EQ(a.num_clusters[j], 3000 / m[j]);
    EXPECT_NEAR(a.adev_std(j, 0), a.adev(j, 0) / std::sqrt(2.0 * (3000 / m[j] - 1)), 1e-15);
  }
}

TEST(Allan, WhiteNoiseFallsAsOneOverSqrtTauWithinItsConfidence) {
  // sigma^2 = N^2 / dt per sample; AVAR(tau) = N^2 / tau.
  const double dt = 0.005, density = 2e-3;
  const Eigen::MatrixXd y = WhiteNoise(400000, 3, density / std::sqrt(dt), 2);
  const auto m = LogSpacedClusterSizes(y.rows(), 5.0, 10);
  const AllanDeviation a = OverlappingAllanDeviation(y, dt, m);
  int outside = 0, total = 0;
  for (size_t j = 0; j < m.size(); ++j) {
    for (int c = 0; c < 3; ++c) {
      const double expected = density / std::sqrt(a.tau_s[j]);
      outside += std::abs(a.adev(j, c) - expected) > 3.0 * a.adev_std(j, c);
      ++total;
    }
  }
  // The stated std is conservative for white noise (the overlapping estimator does better).
  EXPECT_LE(outside, total / 50) << outside << " of " << total << " beyond 3 stated sigmas";
}

TEST(Allan, RandomWalkRisesAsSqrtTauOverThree) {
  // Rate random walk K: the rate takes steps K sqrt(dt); AVAR(tau) = K^2 tau / 3.
  const double dt = 0.01, k_density = 1e-3;
  const int n = 300000;
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::MatrixXd y(n, 1);
  double b = 0.0;
  for (int i = 0; i < n; ++i) {
    y(i, 0) = b;
    b += k_density * std::sqrt(dt) * normal(rng);
  }
  const std::vector<std::int64_t> m = {100, 1000, 10000};
  const AllanDeviation a = OverlappingAllanDeviation(y, dt, m);
  for (size_t j = 0; j < m.size(); ++j) {
    const double expected = k_density * std::sqrt(a.tau_s[j] / 3.0);
    EXPECT_NEAR(a.adev(j, 0), expected, 3.0 * a.adev_std(j, 0)) << "tau " << a.tau_s[j];
  }
}

TEST(Allan, SameBitsWhateverTheThreadCount) {
  const Eigen::MatrixXd y = WhiteNoise(50000, 6, 0.1, 4);
  const auto m = LogSpacedClusterSizes(y.rows(), 10.0, 3);
  const AllanDeviation one = OverlappingAllanDeviation(y, 0.005, m, 1);
  const AllanDeviation three = OverlappingAllanDeviation(y, 0.005, m, 3);
  EXPECT_EQ((one.adev - three.adev).cwiseAbs().maxCoeff(), 0.0);
}

TEST(Allan, LogOptionsCheckHoldsEveryRange) {
  EXPECT_NO_THROW(ImuLogOptions{}.Check());
  const auto refused = [](auto edit) {
    ImuLogOptions o;
    edit(o);
    EXPECT_THROW(o.Check(), std::invalid_argument);
  };
  refused([](ImuLogOptions& o) { o.taus_per_decade = 0; });
  refused([](ImuLogOptions& o) { o.taus_per_decade = 100.01; });
  refused([](ImuLogOptions& o) { o.min_clusters = 1; });
  refused([](ImuLogOptions& o) { o.block_s = 0; });
  refused([](ImuLogOptions& o) { o.gap_factor = 1; });
  refused([](ImuLogOptions& o) { o.num_threads = 0; });
}

TEST(Allan, RejectsClusterSizesBeyondHalfTheSamples) {
  const Eigen::MatrixXd y = WhiteNoise(100, 1, 1.0, 5);
  EXPECT_THROW(OverlappingAllanDeviation(y, 0.01, {51}), std::invalid_argument);
  EXPECT_THROW(OverlappingAllanDeviation(y, 0.01, {0}), std::invalid_argument);
  EXPECT_THROW(OverlappingAllanDeviation(y, 0.0, {1}), std::invalid_argument);
}

class ImuLogTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("allan_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  // n rows at 200 Hz from t0; `skip` drops those sample indices (gaps); CRLF like EuRoC's files.
  std::string Write(int n, const std::vector<int>& skip = {}, double stuck = NAN, int stuck_from = -1,
                    int stuck_len = 0) {
    const std::string path = (dir_ / "data.csv").string();
    std::ofstream f(path, std::ios::binary);
    f << "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
         "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\r\n";
    std::mt19937_64 rng(7);
    std::normal_distribution<double> normal(0.0, 1.0);
    for (int i = 0; i < n; ++i) {
      if (std::find(skip.begin(), skip.end(), i) != skip.end()) continue;
      double v[6];
      for (int c = 0; c < 6; ++c) v[c] = (c < 3 ? 0.002 : 0.02) * normal(rng) + (c == 5 ? 9.8 : 0.0);
      if (i >= stuck_from && i < stuck_from + stuck_len) v[0] = stuck;
      char line[256];
      std::snprintf(line, sizeof(line), "%lld,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f\r\n",
                    static_cast<long long>(1403715000000000000LL + 5000000LL * i), v[0], v[1], v[2], v[3],
                    v[4], v[5]);
      f << line;
    }
    return path;
  }
  fs::path dir_;
};

TEST_F(ImuLogTest, ReadsPeriodMeansBlocksAndTheCurve) {
  const std::string path = Write(5000);
  const ImuLogAnalysis r = AnalyseImuLog(path, ImuLogOptions{});
  EXPECT_EQ(r.num_samples, 5000);
  EXPECT_EQ(r.nominal_period_ns, 5000000);
  EXPECT_NEAR(r.period_s, 0.005, 1e-12);
  EXPECT_EQ(r.num_gaps, 0);
  EXPECT_NEAR(r.mean[5], 9.8, 0.002);
  ASSERT_EQ(r.block_means.rows(), 25);  // 1 s blocks of 200 samples
  EXPECT_EQ(r.block_first_line.front(), 2);
  EXPECT_EQ(r.block_first_line[1], 202);
  ASSERT_FALSE(r.allan.tau_s.empty());
  EXPECT_NEAR(r.allan.tau_s.front(), 0.005, 1e-12);
  EXPECT_LE(r.allan.num_clusters.back(), 5000 / 3 + 1);
  EXPECT_GE(r.allan.num_clusters.back(), 3);
  for (int c = 0; c < 6; ++c) EXPECT_LT(r.max_run[c].length, 3);
}

TEST_F(ImuLogTest, FindsGapsWithTheirLines) {
  // Samples 2000-2009 missing: the step before sample 2010 is 11 periods. Line = index + 2 - 10.
  std::vector<int> skip;
  for (int i = 2000; i < 2010; ++i) skip.push_back(i);
  const ImuLogAnalysis r = AnalyseImuLog(Write(4000, skip), ImuLogOptions{});
  ASSERT_EQ(r.num_gaps, 1);
  EXPECT_EQ(r.gaps[0].line, 2010 + 2 - 10);
  EXPECT_EQ(r.gaps[0].missing_samples, 10);
  EXPECT_NEAR(r.gaps[0].duration_s, 0.055, 1e-12);
  EXPECT_NEAR(r.gap_seconds, 0.050, 1e-12);
  EXPECT_NEAR(r.period_s, 0.005, 1e-12);  // the gap does not enter the period
}

TEST_F(ImuLogTest, FindsAValueStuckAtARail) {
  const ImuLogAnalysis r =
      AnalyseImuLog(Write(3000, {}, /*stuck=*/0.05, /*from=*/1000, /*len=*/40), ImuLogOptions{});
  EXPECT_EQ(r.max_run[0].value, 0.05);
  EXPECT_EQ(r.max_run[0].length, 40);
  EXPECT_EQ(r.max_run[0].line, 1002);
  EXPECT_LT(r.min_run[0].length, 3);
}

TEST_F(ImuLogTest, RefusesStampsThatDoNotIncreaseNamingTheLine) {
  const std::string path = Write(500);
  // Swap two rows: line 101 then becomes earlier than line 100.
  std::ifstream in(path, std::ios::binary);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  in.close();
  std::swap(lines[99], lines[100]);
  std::ofstream out(path, std::ios::binary);
  for (const auto& l : lines) out << l << "\n";
  out.close();
  try {
    AnalyseImuLog(path, ImuLogOptions{});
    FAIL() << "expected a FormatError";
  } catch (const io::FormatError& e) {
    EXPECT_EQ(e.line(), 101);
    EXPECT_NE(std::string(e.what()).find("not after the previous"), std::string::npos) << e.what();
  }
}

TEST_F(ImuLogTest, RefusesTooFewSamplesAndBadRows) {
  EXPECT_THROW(AnalyseImuLog(Write(50), ImuLogOptions{}), io::FormatError);
  const std::string path = Write(300);
  std::ofstream(path, std::ios::app) << "1403715999000000000,1,2,3\n";
  try {
    AnalyseImuLog(path, ImuLogOptions{});
    FAIL() << "expected a FormatError";
  } catch (const io::FormatError& e) {
    EXPECT_EQ(e.line(), 302);
  }
}

}  // namespace
}  // namespace eurocalib::imu
