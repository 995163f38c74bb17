// Ground-truth alignment: the tracker stream after cleaning, and its interpolation (internal to
// the groundtruth_* files).
//
// Cleaning, in order: (1) stamps must increase strictly (a sample stamped at or before the last
// kept one is dropped); (2) a sample that jumps implausibly far from the last accepted one (faster
// than max_tracker_speed_m_s / max_tracker_rate_rad_s, plus a small allowance for noise) is
// dropped, unless a run of such jumps shows that the last accepted sample was the odd one out;
// (3) dropouts and irregular stamps are counted on the stream as recorded.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/time.h"
#include "calib/solvers/groundtruth_alignment.h"

namespace eurocalib::solvers::groundtruth {

struct CleanTracker {
  std::vector<double> t;  // s since t0, tracker clock
  std::vector<TimestampNs> t_ns;
  std::vector<Eigen::Vector3d> p;
  std::vector<Eigen::Quaterniond> q;  // sign-continuous; identity for a position tracker
  std::vector<bool> gap_after;        // a dropout follows sample i
};

// Throws std::invalid_argument when fewer than 10 samples have increasing stamps.
CleanTracker Clean(const TrackerSamples& in, TimestampNs t0, const GroundTruthOptions& opt,
                   TrackerCleaning* stats);

// Orientation and position of the tracker at time t (tracker clock, s since t0) by slerp / lerp.
struct TrackerInterp {
  const CleanTracker& tr;
  int Find(double t) const;  // index i with t[i] <= t < t[i+1], clamped to the stream
  void At(double t, Eigen::Quaterniond* q, Eigen::Vector3d* p) const;
};

}  // namespace eurocalib::solvers::groundtruth
