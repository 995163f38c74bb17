// Gaps in a time stream (IMU, camera frames, tracker samples): the one rule every command uses.
//
//   period   = median of the positive intervals between consecutive stamps
//   gap      = an interval t[i+1] - t[i] > max(kPeriodFactor * period, kMinGapS)
//
// Why 5 periods: a lost sample or two, stamp jitter and the odd skipped camera frame (intervals
// of 2-3 periods) are routine in recorded data and harmless to every solver here; five periods
// is well past them. It is also where an IMU interval stops being a sample step: the solvers
// integrate one interval by a midpoint step whose discretisation error grows as dt^2 (rotation)
// and dt^3 (position), negligible up to a few periods (25 ms at 200 Hz) and not across seconds.
// Why a floor of 20 ms: for a high-rate stream (a 1 kHz IMU) five periods are a few ms, at the
// level of scheduling jitter, and still bridged exactly enough by one midpoint step.
// Non-increasing stamps are not gaps (they are errors that the readers report).
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

#include "calib/core/statistics.h"
#include "calib/core/time.h"

namespace eurocalib {

constexpr double kGapPeriodFactor = 5.0;  // a gap is longer than this many median periods ...
constexpr double kMinGapS = 0.02;         // ... and than this, s

struct Gap {
  std::size_t index = 0;     // the last stamp before the gap: t_ns[index], the first after: t_ns[index + 1]
  TimestampNs start_ns = 0;  // t_ns[index]
  TimestampNs end_ns = 0;    // t_ns[index + 1]
  double length_s() const { return SecondsSince(end_ns, start_ns); }
};

// Median of the positive intervals, s (NaN with none).
inline double MedianPeriod(const std::vector<TimestampNs>& t_ns) {
  std::vector<double> dt;
  dt.reserve(t_ns.size());
  for (std::size_t i = 1; i < t_ns.size(); ++i) {
    if (t_ns[i] > t_ns[i - 1]) dt.push_back(SecondsSince(t_ns[i], t_ns[i - 1]));
  }
  return stats::Median(std::move(dt));
}

// The shortest interval that counts as a gap for a stream of this median period, s.
inline double GapThreshold(double median_period_s) {
  return std::max(kGapPeriodFactor * median_period_s, kMinGapS);
}

// The gaps of a stream, in order (none for fewer than 2 increasing stamps).
inline std::vector<Gap> FindGaps(const std::vector<TimestampNs>& t_ns) {
  std::vector<Gap> gaps;
  const double period = MedianPeriod(t_ns);
  if (!(period > 0)) return gaps;
  const double threshold = GapThreshold(period);
  for (std::size_t i = 1; i < t_ns.size(); ++i) {
    if (SecondsSince(t_ns[i], t_ns[i - 1]) > threshold) gaps.push_back({i - 1, t_ns[i - 1], t_ns[i]});
  }
  return gaps;
}

}  // namespace eurocalib
