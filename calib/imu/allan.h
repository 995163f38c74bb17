// Overlapping Allan deviation of uniformly sampled signals, streamed from cumulative sums, and the
// reading of a static IMU log (data.csv) into it with the checks a noise analysis needs.
//
// For samples y_i (i = 0..n-1) at period dt, the integrated signal x_k = dt sum_{i<k} (y_i - y_0),
// k = 0..n, gives the overlapping Allan variance at cluster size m (tau = m dt):
//
//   AVAR(m) = 1 / (2 tau^2 (n + 1 - 2m)) sum_{k=0}^{n-2m} (x_{k+2m} - 2 x_{k+m} + x_k)^2
//
// (IEEE Std 952-1997 annex C; allantools.oadev with data_type "freq"). Subtracting y_0 changes no
// second difference and keeps x small, so the sums lose no precision over hours of data. The
// confidence of each tau comes from its K = floor(n / m) independent (non-overlapping) clusters:
// the relative standard deviation of the Allan deviation is 1 / sqrt(2 (K - 1)) (IEEE 952, C.2),
// which the overlapping estimator beats by up to ~20 % for white noise; it is the conservative,
// noise-type-free figure.
//
// Memory: one double per sample and channel (48 bytes per 6-axis sample: ~100 MB for 3 h at
// 200 Hz). The sums run blockwise over k with every tau per block, so each block of x is read
// from memory once for all small taus; the result is the same whatever the thread count (each
// block's partial sums are added in block order).
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>

#include "calib/core/time.h"

namespace eurocalib::imu {

struct AllanDeviation {
  std::vector<std::int64_t> cluster_size;  // m, samples per cluster
  std::vector<double> tau_s;               // m * dt
  std::vector<std::int64_t> num_clusters;  // K = floor(n / m), independent clusters
  Eigen::MatrixXd adev;                    // taus x channels, signal units
  Eigen::MatrixXd adev_std;                // adev / sqrt(2 (K - 1))
};

// Cluster sizes 1 <= m <= n / min_clusters, log-spaced: m_j = round(10^(j / per_decade)), j = 0,
// 1, ..., with duplicates removed. Throws std::invalid_argument for per_decade <= 0 or
// min_clusters < 2.
std::vector<std::int64_t> LogSpacedClusterSizes(std::int64_t num_samples, double per_decade,
                                                std::int64_t min_clusters);

// The cumulative sums of a multi-channel signal, appended one sample at a time.
class AllanAccumulator {
 public:
  explicit AllanAccumulator(int num_channels);
  void Add(const double* sample);  // num_channels values
  std::int64_t num_samples() const { return n_; }
  int num_channels() const { return static_cast<int>(x_.size()); }

  // Overlapping Allan deviation at the given cluster sizes (each 1 <= m, 2m <= n), for sample
  // period dt_s. num_threads <= 0: hardware concurrency; the result does not depend on it.
  AllanDeviation Compute(double dt_s, const std::vector<std::int64_t>& cluster_sizes,
                         int num_threads = 1) const;
  // Means of consecutive blocks of `block` samples: floor(n / block) rows x channels.
  Eigen::MatrixXd BlockMeans(std::int64_t block) const;
  Eigen::VectorXd Mean() const;

 private:
  std::vector<std::vector<double>> x_;  // per channel: x_0 = 0, x_k = sum_{i<k} (y_i - y_0)
  std::vector<double> y0_;
  std::int64_t n_ = 0;
};

// Overlapping Allan deviation of in-memory samples (rows = samples, columns = channels).
AllanDeviation OverlappingAllanDeviation(const Eigen::MatrixXd& samples, double dt_s,
                                         const std::vector<std::int64_t>& cluster_sizes, int num_threads = 1);

// --- a static IMU recording ---------------------------------------------------------------

struct ImuLogOptions {
  double taus_per_decade = 10.0;  // log spacing of the cluster sizes
  std::int64_t min_clusters = 3;  // the largest tau keeps this many independent clusters
  double block_s = 1.0;           // block means returned for the static checks and plots, s
  double gap_factor = 1.5;        // a stamp step beyond gap_factor x the nominal period is a gap
  // >= 1, for the Allan sums (default: every core); the result does not depend on it.
  int num_threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  void Check() const;  // throws std::invalid_argument
};

struct ImuGap {
  int line = 0;                      // data.csv line of the sample after the gap
  TimestampNs t_ns = 0;              // its stamp
  double duration_s = 0.0;           // stamp step
  std::int64_t missing_samples = 0;  // round(step / period) - 1
};

// Per channel: the longest run of consecutive samples equal to the channel's largest (or
// smallest) value. Continuous noise never repeats its extreme; a run of 3 or more is a rail.
struct ExtremeRun {
  double value = 0.0;
  std::int64_t length = 0;
  int line = 0;  // first line of the run
};

struct ImuLogAnalysis {
  std::string path;
  std::int64_t num_samples = 0;
  TimestampNs first_ns = 0, last_ns = 0;
  TimestampNs nominal_period_ns = 0;  // median of the first (up to) 1001 stamp steps
  double period_s = 0.0;              // mean step between samples apart from gaps: the Allan dt
  std::vector<ImuGap> gaps;           // the first 100
  std::int64_t num_gaps = 0;
  double gap_seconds = 0.0;  // total time in gaps (beyond one period each)
  Eigen::VectorXd mean;      // per channel
  std::vector<ExtremeRun> max_run, min_run;
  AllanDeviation allan;
  double block_s = 0.0;               // block length of block_means, s
  Eigen::MatrixXd block_means;        // rows: consecutive blocks, columns: channels
  std::vector<int> block_first_line;  // data.csv line of each block's first sample
};

// Reads an IMU data.csv (csv.md, 6 channels: gyro xyz, accel xyz) in one streamed pass.
// Throws io::FormatError (file:line) on a malformed row or a stamp not after the previous one,
// and on fewer than 100 samples. `interrupted` is polled every 65536 rows; when it returns true
// the read stops with std::runtime_error("interrupted").
ImuLogAnalysis AnalyseImuLog(const std::string& path, const ImuLogOptions& options,
                             const std::function<bool()>& interrupted = nullptr);

}  // namespace eurocalib::imu
