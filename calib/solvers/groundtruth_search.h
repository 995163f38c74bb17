// Ground-truth alignment: the signals of the offset search and the search itself (internal to
// the groundtruth_* files).
//
// Both clocks are resampled on uniform grids of step h (the median IMU period) and smoothed by
// the same Gaussian, so the smoothing delays neither signal relative to the other:
//   pose tracker:      |w_B| (gyro) against |w_S|, w_S = Log(q_i^-1 q_i+1) / dt at interval midpoints;
//   position tracker:  |f_B|^2 (accelerometer) against a_R, the second difference of the positions.
// Samples whose smoothing kernel reaches a dropout or the end of the stream are marked invalid;
// so are IMU grid samples whose kernel reaches an IMU gap (calib/core/gaps.h), where linear
// resampling would invent a signal.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/time.h"
#include "calib/solvers/groundtruth_alignment.h"
#include "calib/solvers/groundtruth_tracker.h"

namespace eurocalib::solvers::groundtruth {

struct Signals {
  double h = 0.005;  // grid step, s
  // IMU grid (IMU clock).
  double imu_t0 = 0.0;
  Eigen::MatrixX3d gyro, accel;  // smoothed
  Eigen::VectorXd imu_norm;      // |gyro| (pose) or |accel|^2 (position)
  std::vector<bool> imu_valid;
  // Tracker grid (tracker clock).
  double trk_t0 = 0.0;
  Eigen::MatrixX3d trk_vec;  // smoothed w_S (pose) or a_R (position)
  Eigen::VectorXd trk_norm;  // |trk_vec|
  std::vector<bool> trk_valid;
};

// Throws std::invalid_argument unless the IMU has >= 100 samples, a gyro and an accelerometer
// row per stamp, and strictly increasing stamps (what MakeSignals and the solver rely on).
void CheckImu(const ImuSamples& imu);

Signals MakeSignals(const ImuSamples& imu, TimestampNs t0, const CleanTracker& tr, bool pose,
                    double smoothing_s);

// Coarse grid over +-search_range_s, then a fine grid (step / 20) over +-2 coarse steps around
// the best lag and a parabola through the best three fine scores.
OffsetSearch SearchOffset(const Signals& s, bool pose, const GroundTruthOptions& opt);

// Linear interpolation of a uniformly sampled signal x(t0 + i h) at t; false outside.
// x by reference (a column of a signal matrix is not copied: this runs once per sample).
bool SampleUniform(const Eigen::Ref<const Eigen::VectorXd>& x, double t0, double h, double t, double* out);
// Whether the IMU grid has valid samples on both sides of t (IMU clock).
bool ImuValidAt(const Signals& s, double t);

// Matched angular rates at a lag: w_B (smoothed gyro) and w_S (smoothed tracker rate).
struct MatchedRates {
  std::vector<Eigen::Vector3d> body, sensor;
};
MatchedRates MatchRates(const Signals& s, double lag);

// RMS of |w_B - bias - R_BS w_S| over matched rates (0 when there are none).
double RateRms(const MatchedRates& m, const Eigen::Quaterniond& rotation_BS, const Eigen::Vector3d& bias);

}  // namespace eurocalib::solvers::groundtruth
