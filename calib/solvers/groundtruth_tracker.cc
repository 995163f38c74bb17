#include "calib/solvers/groundtruth_tracker.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "calib/core/statistics.h"

namespace eurocalib::solvers::groundtruth {
namespace {

Eigen::Quaterniond Orientation(const TrackerSamples& in, int i) {
  const auto& r = in.orientation_wxyz.row(i);
  return Eigen::Quaterniond(r[0], r[1], r[2], r[3]).normalized();
}

// Rows with stamps strictly after the last kept one.
std::vector<int> IncreasingRows(const TrackerSamples& in, TrackerCleaning* stats) {
  std::vector<int> idx;
  idx.reserve(in.t_ns.size());
  for (int i = 0; i < static_cast<int>(in.t_ns.size()); ++i) {
    if (!idx.empty() && in.t_ns[i] <= in.t_ns[idx.back()]) {
      ++stats->num_non_increasing;
      continue;
    }
    idx.push_back(i);
  }
  return idx;
}

// Whether sample i is a plausible successor of sample g: it moved no faster than the limits,
// with an allowance (2 cm, 0.05 rad) for the tracker noise over short gaps.
bool Plausible(const TrackerSamples& in, const GroundTruthOptions& opt, int g, int i) {
  const double dt = (in.t_ns[i] - in.t_ns[g]) * 1e-9;
  if ((in.position.row(i) - in.position.row(g)).norm() > opt.max_tracker_speed_m_s * dt + 0.02) return false;
  if (opt.tracker != TrackerKind::kPose) return true;
  return Orientation(in, i).angularDistance(Orientation(in, g)) <= opt.max_tracker_rate_rad_s * dt + 0.05;
}

// Drops implausible jumps relative to the last accepted sample. A run of rejections as long as
// reset_after means the last accepted sample was itself the outlier: it is dropped and the
// stream restarts from the run.
std::vector<int> DropJumps(const TrackerSamples& in, const GroundTruthOptions& opt,
                           const std::vector<int>& idx, int reset_after, TrackerCleaning* stats) {
  std::vector<int> keep;
  keep.reserve(idx.size());
  size_t j = 0;
  while (j < idx.size()) {
    if (keep.empty() || Plausible(in, opt, keep.back(), idx[j])) {
      keep.push_back(idx[j++]);
      continue;
    }
    const int g = keep.back();
    size_t k = j;
    while (k < idx.size() && k - j < static_cast<size_t>(reset_after) && !Plausible(in, opt, g, idx[k])) ++k;
    if (k - j >= static_cast<size_t>(reset_after)) {
      keep.pop_back();
      ++stats->num_jump_outliers;
      keep.push_back(idx[j++]);
    } else {
      stats->num_jump_outliers += static_cast<int>(k - j);
      j = k;
    }
  }
  return keep;
}

// Dropouts (gap > dropout_factor * nominal) and irregular stamps, and the robust jitter of the
// regular gaps, on the stream as recorded.
void CountGaps(const std::vector<double>& gaps, double nominal, const GroundTruthOptions& opt,
               TrackerCleaning* stats) {
  std::vector<double> jitter;
  for (double gap : gaps) {
    if (gap > opt.dropout_factor * nominal) {
      ++stats->num_dropouts;
      stats->dropout_total_s += gap - nominal;
      stats->longest_dropout_s = std::max(stats->longest_dropout_s, gap);
    } else {
      if (std::abs(gap - nominal) > opt.irregular_fraction * nominal) ++stats->num_irregular;
      jitter.push_back(gap - nominal);
    }
  }
  // Every gap a dropout leaves nothing to measure the jitter on: report none rather than NaN.
  stats->stamp_jitter_s = jitter.empty() ? 0.0 : stats::ZeroMadSigma(jitter);
}

}  // namespace

CleanTracker Clean(const TrackerSamples& in, TimestampNs t0, const GroundTruthOptions& opt,
                   TrackerCleaning* stats) {
  const bool pose = opt.tracker == TrackerKind::kPose;
  stats->num_input = static_cast<int>(in.t_ns.size());
  const std::vector<int> idx = IncreasingRows(in, stats);
  if (idx.size() < 10) throw std::invalid_argument("tracker: fewer than 10 samples with increasing stamps");
  std::vector<double> gaps;
  for (size_t j = 1; j < idx.size(); ++j) gaps.push_back((in.t_ns[idx[j]] - in.t_ns[idx[j - 1]]) * 1e-9);
  const double nominal = stats::Median(gaps);  // >= 9 gaps, all > 0
  stats->nominal_period_s = nominal;
  const int reset_after = std::max(5, static_cast<int>(std::lround(0.2 / nominal)));
  const std::vector<int> keep = DropJumps(in, opt, idx, reset_after, stats);

  CleanTracker out;
  for (int i : keep) {
    out.t_ns.push_back(in.t_ns[i]);
    out.t.push_back(SecondsSince(in.t_ns[i], t0));
    out.p.push_back(in.position.row(i).transpose());
    Eigen::Quaterniond q = pose ? Orientation(in, i) : Eigen::Quaterniond::Identity();
    if (!out.q.empty() && out.q.back().dot(q) < 0.0) q.coeffs() *= -1.0;
    out.q.push_back(q);
  }
  // gap_after marks gaps of the cleaned stream that the rate signals must not bridge.
  out.gap_after.assign(out.t.size(), false);
  for (size_t i = 1; i < out.t.size(); ++i) {
    if (out.t[i] - out.t[i - 1] > opt.dropout_factor * nominal) out.gap_after[i - 1] = true;
  }
  CountGaps(gaps, nominal, opt, stats);
  return out;
}

int TrackerInterp::Find(double t) const {
  auto it = std::upper_bound(tr.t.begin(), tr.t.end(), t);
  const int i = static_cast<int>(it - tr.t.begin()) - 1;
  return std::clamp(i, 0, static_cast<int>(tr.t.size()) - 2);
}

void TrackerInterp::At(double t, Eigen::Quaterniond* q, Eigen::Vector3d* p) const {
  const int i = Find(t);
  const double f = std::clamp((t - tr.t[i]) / (tr.t[i + 1] - tr.t[i]), 0.0, 1.0);
  *q = tr.q[i].slerp(f, tr.q[i + 1]);
  *p = (1.0 - f) * tr.p[i] + f * tr.p[i + 1];
}

}  // namespace eurocalib::solvers::groundtruth
