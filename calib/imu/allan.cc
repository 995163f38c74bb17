#include "calib/imu/allan.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <stdexcept>
#include <thread>

#include "calib/io/csv.h"
#include "calib/io/errors.h"

namespace eurocalib::imu {

std::vector<std::int64_t> LogSpacedClusterSizes(std::int64_t num_samples, double per_decade,
                                                std::int64_t min_clusters) {
  if (!(per_decade > 0)) throw std::invalid_argument("taus per decade must be > 0");
  if (min_clusters < 2) throw std::invalid_argument("min_clusters must be >= 2");
  std::vector<std::int64_t> m;
  const std::int64_t max_m = num_samples / min_clusters;
  for (int j = 0;; ++j) {
    const auto v = static_cast<std::int64_t>(std::llround(std::pow(10.0, j / per_decade)));
    if (v > max_m) break;
    if (m.empty() || v != m.back()) m.push_back(v);
  }
  return m;
}

namespace {

// sum_{k0 <= k < k1} (x_{k+2m} - 2 x_{k+m} + x_k)^2 with four fixed lanes (k mod 4), so the
// compiler may vectorise while the rounding never depends on memory alignment.
double SumSquaredSecondDifferences(const double* x, std::int64_t k0, std::int64_t k1, std::int64_t m) {
  double s[4] = {0.0, 0.0, 0.0, 0.0};
  std::int64_t k = k0;
  for (; k + 4 <= k1; k += 4) {
    for (int l = 0; l < 4; ++l) {
      const double d = x[k + l + 2 * m] - 2.0 * x[k + l + m] + x[k + l];
      s[l] += d * d;
    }
  }
  for (int l = 0; k < k1; ++k, ++l) {
    const double d = x[k + 2 * m] - 2.0 * x[k + m] + x[k];
    s[l] += d * d;
  }
  return (s[0] + s[1]) + (s[2] + s[3]);
}

}  // namespace

AllanAccumulator::AllanAccumulator(int num_channels) {
  if (num_channels < 1) throw std::invalid_argument("AllanAccumulator needs at least one channel");
  x_.assign(num_channels, std::vector<double>{0.0});
  y0_.assign(num_channels, 0.0);
}

void AllanAccumulator::Add(const double* sample) {
  if (n_ == 0)
    for (size_t c = 0; c < x_.size(); ++c) y0_[c] = sample[c];
  for (size_t c = 0; c < x_.size(); ++c) x_[c].push_back(x_[c].back() + (sample[c] - y0_[c]));
  ++n_;
}

Eigen::VectorXd AllanAccumulator::Mean() const {
  Eigen::VectorXd m(num_channels());
  for (int c = 0; c < num_channels(); ++c) m[c] = n_ ? y0_[c] + x_[c][n_] / n_ : 0.0;
  return m;
}

Eigen::MatrixXd AllanAccumulator::BlockMeans(std::int64_t block) const {
  if (block < 1) throw std::invalid_argument("block must be >= 1 sample");
  const std::int64_t rows = n_ / block;
  Eigen::MatrixXd out(rows, num_channels());
  for (int c = 0; c < num_channels(); ++c)
    for (std::int64_t r = 0; r < rows; ++r)
      out(r, c) = y0_[c] + (x_[c][(r + 1) * block] - x_[c][r * block]) / static_cast<double>(block);
  return out;
}

AllanDeviation AllanAccumulator::Compute(double dt_s, const std::vector<std::int64_t>& cluster_sizes,
                                         int num_threads) const {
  if (!(dt_s > 0) || !std::isfinite(dt_s)) throw std::invalid_argument("sample period must be > 0");
  for (size_t j = 0; j < cluster_sizes.size(); ++j) {
    const std::int64_t m = cluster_sizes[j];
    if (m < 1 || 2 * m > n_) {
      throw std::invalid_argument("cluster size " + std::to_string(m) + " outside [1, n/2] for " +
                                  std::to_string(n_) + " samples");
    }
  }
  const int nc = num_channels();
  const int nt = static_cast<int>(cluster_sizes.size());
  // Blocks of k: every tau's sum over one block of k, then the blocks added in order. A block
  // of x and its neighbours stay in cache across the small taus.
  constexpr std::int64_t kBlock = 4096;
  const std::int64_t k_end = n_ + 1;  // x has n + 1 entries; the largest tau range is k < n + 1 - 2m
  const std::int64_t num_blocks = (k_end + kBlock - 1) / kBlock;
  std::vector<double> partial(static_cast<size_t>(num_blocks) * nt * nc, 0.0);
  auto run_block = [&](std::int64_t b) {
    const std::int64_t k0 = b * kBlock;
    for (int j = 0; j < nt; ++j) {
      const std::int64_t m = cluster_sizes[j];
      const std::int64_t k1 = std::min(k0 + kBlock, n_ + 1 - 2 * m);
      if (k1 <= k0) continue;
      for (int c = 0; c < nc; ++c) {
        partial[(static_cast<size_t>(b) * nt + j) * nc + c] =
            SumSquaredSecondDifferences(x_[c].data(), k0, k1, m);
      }
    }
  };
  int threads =
      num_threads > 0 ? num_threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = static_cast<int>(std::min<std::int64_t>(threads, num_blocks));
  if (threads <= 1) {
    for (std::int64_t b = 0; b < num_blocks; ++b) run_block(b);
  } else {
    std::atomic<std::int64_t> next{0};
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t) {
      pool.emplace_back([&]() {
        for (std::int64_t b; (b = next.fetch_add(1)) < num_blocks;) run_block(b);
      });
    }
    for (auto& th : pool) th.join();
  }

  AllanDeviation out;
  out.cluster_size = cluster_sizes;
  out.adev.resize(nt, nc);
  out.adev_std.resize(nt, nc);
  for (int j = 0; j < nt; ++j) {
    const std::int64_t m = cluster_sizes[j];
    const double tau = m * dt_s;
    const std::int64_t terms = n_ + 1 - 2 * m;
    const std::int64_t clusters = n_ / m;
    out.tau_s.push_back(tau);
    out.num_clusters.push_back(clusters);
    // x holds sums of samples; dt x is the integrated signal of the formula above.
    const double scale = dt_s * dt_s / (2.0 * tau * tau * static_cast<double>(terms));
    const double rel_std = clusters > 1 ? 1.0 / std::sqrt(2.0 * (clusters - 1)) : INFINITY;
    for (int c = 0; c < nc; ++c) {
      double s = 0.0;
      for (std::int64_t b = 0; b < num_blocks; ++b) s += partial[(static_cast<size_t>(b) * nt + j) * nc + c];
      out.adev(j, c) = std::sqrt(s * scale);
      out.adev_std(j, c) = out.adev(j, c) * rel_std;
    }
  }
  return out;
}

AllanDeviation OverlappingAllanDeviation(const Eigen::MatrixXd& samples, double dt_s,
                                         const std::vector<std::int64_t>& cluster_sizes, int num_threads) {
  AllanAccumulator acc(static_cast<int>(samples.cols()));
  Eigen::VectorXd row(samples.cols());
  for (Eigen::Index i = 0; i < samples.rows(); ++i) {
    row = samples.row(i).transpose();
    acc.Add(row.data());
  }
  return acc.Compute(dt_s, cluster_sizes, num_threads);
}

void ImuLogOptions::Check() const {
  if (!(taus_per_decade > 0 && taus_per_decade <= 100))
    throw std::invalid_argument("taus per decade must be in (0, 100]");
  if (min_clusters < 2) throw std::invalid_argument("min_clusters must be >= 2");
  if (!(block_s > 0)) throw std::invalid_argument("block length must be > 0 s");
  if (!(gap_factor > 1)) throw std::invalid_argument("gap factor must be > 1");
  if (num_threads < 1) throw std::invalid_argument("threads must be >= 1");
}

namespace {

void TrackExtreme(double v, std::int64_t run, int run_line, bool larger, ExtremeRun* e) {
  if (e->length == 0 || (larger ? v > e->value : v < e->value)) {
    *e = ExtremeRun{v, run, run_line};
  } else if (v == e->value && run > e->length) {
    e->length = run;
    e->line = run_line;
  }
}

}  // namespace

ImuLogAnalysis AnalyseImuLog(const std::string& path, const ImuLogOptions& options,
                             const std::function<bool()>& interrupted) {
  options.Check();
  constexpr int kChannels = 6;
  ImuLogAnalysis r;
  r.path = path;
  r.max_run.resize(kChannels);
  r.min_run.resize(kChannels);
  AllanAccumulator acc(kChannels);
  std::vector<TimestampNs> first_steps;              // for the nominal period
  std::vector<std::pair<int, TimestampNs>> pending;  // rows before the nominal period is known
  double prev[kChannels] = {};
  std::int64_t run[kChannels] = {};
  int run_line[kChannels] = {};
  TimestampNs prev_t = 0;
  int prev_line = 0;
  std::int64_t regular_steps = 0;
  double regular_sum_ns = 0.0;
  std::vector<int> lines_for_blocks;  // first line of each sample until the block length is known
  std::int64_t block = 0;

  auto classify_step = [&](TimestampNs step, int line, TimestampNs t) {
    if (step > options.gap_factor * r.nominal_period_ns) {
      ++r.num_gaps;
      const double period = static_cast<double>(r.nominal_period_ns);
      const std::int64_t missing = std::max<std::int64_t>(0, std::llround(step / period) - 1);
      r.gap_seconds += (step - r.nominal_period_ns) * 1e-9;
      if (r.gaps.size() < 100) r.gaps.push_back(ImuGap{line, t, step * 1e-9, missing});
    } else {
      ++regular_steps;
      regular_sum_ns += static_cast<double>(step);
    }
  };
  auto set_nominal = [&]() {
    std::vector<TimestampNs> s = first_steps;
    std::nth_element(s.begin(), s.begin() + s.size() / 2, s.end());
    r.nominal_period_ns = s[s.size() / 2];
    for (size_t i = 0; i < first_steps.size(); ++i)
      classify_step(first_steps[i], pending[i].first, pending[i].second);
    block = std::max<std::int64_t>(1, std::llround(options.block_s * 1e9 / r.nominal_period_ns));
    for (size_t i = 0; i < lines_for_blocks.size(); i += static_cast<size_t>(block))
      r.block_first_line.push_back(lines_for_blocks[i]);
    lines_for_blocks.clear();
  };

  io::ForEachTimedRow(path, io::CsvKind::kImu, [&](int line, TimestampNs t, const double* v) {
    if (r.num_samples > 0) {
      if (t <= prev_t) {
        throw io::FormatError(path, line,
                              "timestamp " + std::to_string(t) + " is not after the previous one (line " +
                                  std::to_string(prev_line) + ": " + std::to_string(prev_t) + ")",
                              "strictly increasing timestamps");
      }
      const TimestampNs step = t - prev_t;
      if (r.nominal_period_ns == 0) {
        first_steps.push_back(step);
        pending.emplace_back(line, t);
        if (first_steps.size() == 1001) set_nominal();
      } else {
        classify_step(step, line, t);
      }
    } else {
      r.first_ns = t;
    }
    if (block == 0) {
      lines_for_blocks.push_back(line);
    } else if (r.num_samples % block == 0) {
      r.block_first_line.push_back(line);
    }
    for (int c = 0; c < kChannels; ++c) {
      if (r.num_samples > 0 && v[c] == prev[c]) {
        ++run[c];
      } else {
        run[c] = 1;
        run_line[c] = line;
      }
      prev[c] = v[c];
      TrackExtreme(v[c], run[c], run_line[c], true, &r.max_run[c]);
      TrackExtreme(v[c], run[c], run_line[c], false, &r.min_run[c]);
    }
    acc.Add(v);
    prev_t = t;
    prev_line = line;
    r.last_ns = t;
    ++r.num_samples;
    if ((r.num_samples & 0xffff) == 0 && interrupted && interrupted())
      throw std::runtime_error("interrupted");
  });
  if (r.num_samples < 100) {
    throw io::FormatError(path, 0, std::to_string(r.num_samples) + " IMU samples",
                          "at least 100 samples of a static recording (hours for the random walk)");
  }
  if (r.nominal_period_ns == 0) set_nominal();
  // Blocks that are not complete at the end are dropped by BlockMeans; so are their lines.
  r.block_first_line.resize(static_cast<size_t>(r.num_samples / block));
  r.period_s = regular_steps > 0 ? regular_sum_ns / regular_steps * 1e-9 : r.nominal_period_ns * 1e-9;
  r.mean = acc.Mean();
  r.block_s = block * r.period_s;
  r.block_means = acc.BlockMeans(block);
  r.allan = acc.Compute(r.period_s,
                        LogSpacedClusterSizes(r.num_samples, options.taus_per_decade, options.min_clusters),
                        options.num_threads);
  return r;
}

}  // namespace eurocalib::imu
