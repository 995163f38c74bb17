// Order statistics and robust scales, the one definition used everywhere.
//
// Empty input (or, for Percentile, no finite value) gives NaN: a statistic of nothing is not a
// number, and NaN makes a caller that forgot the empty case fail a finite check instead of
// silently using 0. Callers that need a fallback say so at the call site.
//
//   Median(v)          = Percentile(v, 50): the middle value, the mean of the two middle values
//                        for an even count (numpy's median)
//   Percentile(v, p)   linear interpolation between closest ranks, numpy's default:
//                        pos = p/100 (n - 1), value = v_(floor pos) + frac(pos) (v_(ceil pos) - v_(floor
//                        pos))
//   MadSigma(v)        kMadToSigma * median(|v_i - median(v)|): the standard deviation of a normal
//                        sample, robust to outliers (kMadToSigma = 1 / Phi^-1(3/4))
//   ZeroMadSigma(v)    kMadToSigma * median(|v_i|): the same for residuals whose mean is zero by model
//   Rms(v)             sqrt(mean(v_i^2))
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

namespace eurocalib::stats {

constexpr double kMadToSigma = 1.482602218505602;  // 1 / Phi^-1(0.75)

inline double Percentile(std::vector<double> v, double p) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double pos = std::clamp(p, 0.0, 100.0) / 100.0 * static_cast<double>(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
  std::nth_element(v.begin(), v.begin() + lo, v.end());
  const double v_lo = v[lo];
  if (lo + 1 >= v.size()) return v_lo;
  // The next rank is the smallest value above position lo.
  const double v_hi = *std::min_element(v.begin() + lo + 1, v.end());
  return v_lo + (pos - static_cast<double>(lo)) * (v_hi - v_lo);
}

inline double Median(std::vector<double> v) { return Percentile(std::move(v), 50.0); }

inline double ZeroMadSigma(std::vector<double> v) {
  for (double& x : v) x = std::abs(x);
  return kMadToSigma * Median(std::move(v));
}

inline double MadSigma(std::vector<double> v) {
  const double m = Median(v);
  for (double& x : v) x -= m;
  return ZeroMadSigma(std::move(v));
}

inline double Rms(const std::vector<double>& v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double ss = 0.0;
  for (double x : v) ss += x * x;
  return std::sqrt(ss / static_cast<double>(v.size()));
}

}  // namespace eurocalib::stats
