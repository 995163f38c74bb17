// Ground-truth alignment in space and time (EuRoC paper, section 5.2).
//
// Estimates, from raw IMU samples and raw tracker measurements (Vicon pose of a marker frame S, or
// Leica position of a prism S, both in the tracker frame R, on the tracker clock):
//   - the body trajectory: one state per IMU sample inside the tracked span (R_RB, p_RB, v_RB,
//     gyro bias, accelerometer bias), i.e. exactly the rows of state_groundtruth_estimate0;
//   - T_BS = body_from_sensor (rotation only for a pose tracker; a prism has no orientation);
//   - gravity g_R in the tracker frame (free direction; |g| estimated with the calibrated IMU
//     model, held at the option otherwise: GroundTruthOptions::estimate_gravity_magnitude);
//   - optionally the IMU intrinsics M_g, M_a (scale-misalignment, calib/imu/imu_intrinsics.h:
//     w_meas = M_g w + b_g, a_meas = M_a a + b_a; the gyroscope defines B, so M_g is lower
//     triangular and M_a full), constant over the sequence;
//   - the clock offset t_body = t_sensor + offset(t_sensor) with
//       constant:          offset(t) = o
//       linear:            offset(t) = o + d (t - t_ref)          (d: drift, s/s)
//       piecewise-linear:  offset(t) = linear interpolation of knot values every knot_spacing_s.
//
// Why states at the IMU rate (not a B-spline): the output is a state per IMU stamp, the IMU is the
// only high-rate signal, and one state per sample needs no knot-rate choice that would low-pass the
// trajectory; consecutive states are one sample apart, so "preintegration" is a single midpoint
// step (calib/imu/imu_residuals.h). The normal equations are banded plus a few dense global
// columns, which sparse Cholesky solves in well under a second per iteration for 25k states.
//
// IMU gaps (calib/core/gaps.h: an interval longer than max(5 median periods, 20 ms)) are not
// bridged: one midpoint step across seconds is not a measurement. The states are split there into
// segments, each with its own trajectory and biases, that share T_BS, gravity and the clock
// offset; a segment shorter than min_segment_s is dropped (no states, its tracker samples unused)
// and the result says so. Tracker dropouts need no split: the IMU chain bridges them.
//
// Stages (unattended; the names are those of RunHooks progress and of `stage_seconds`):
//   validate input -> clean tracker stream (non-increasing stamps, implausible jumps such as a
//   Vicon frame flipping; dropouts and irregular stamps are counted) -> offset search
//   (coarse-to-fine on smoothed signals, pose: |gyro| vs |tracker angular rate|; position:
//   |accel|^2 vs the tracker's second derivative with gravity solved per lag) -> initialise
//   (R_BS and gyro bias from matched angular rates by FitRotationWithOffset, the states, gravity)
//   -> robust solve (Huber loss, prior tracker noise) -> reweighted solves (tracker noise
//   re-estimated from the residuals, outliers gated, plain least squares until the
//   tracker-to-state association settles) -> IMU model (auto: robust score test of the IMU matrices at
//   identity, and a scale-misalignment solve when it rejects) -> statistics -> covariance (marginal, of the
//   global parameters) -> trust.
//
// Parameterisation: every rotation block (the per-state R_RB and R_BS) moves on the left,
// R <- Exp(d) R (calib/core/manifolds.h NewRotationManifold); gravity is world_R_gravity with a
// 2-dof tilt (NewGravityManifold) and |g| = gravity_magnitude + dg, dg a scalar block.
// Covariances are in these tangents.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/constants.h"
#include "calib/core/rigid3d.h"
#include "calib/core/time.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/io/sensor_yaml.h"
#include "calib/solvers/common.h"

namespace eurocalib::solvers {

enum class TrackerKind { kPose, kPosition };
enum class OffsetModel { kConstant, kLinear, kPiecewiseLinear };
// imu::ImuModel; auto: calibrated, then the score test of the matrices; when it rejects
// (p < imu_model_check_p_value) and the refit is plausible, scale-misalignment.
using imu::ImuModel;

struct GroundTruthOptions {
  TrackerKind tracker = TrackerKind::kPose;
  OffsetModel offset_model = OffsetModel::kLinear;
  double knot_spacing_s = 10.0;         // piecewise-linear offset: knot spacing, s (tracker clock)
  double search_range_s = 2.0;          // offset search over [-range, +range], s (>= 1)
  double search_coarse_step_s = 0.005;  // first grid step of the search, s
  double search_smoothing_s = 0.02;     // Gaussian sigma applied to both signals before the search, s
  // |g|, m/s^2: the value held where the data cannot tell it (see estimate_gravity_magnitude).
  double gravity_magnitude = kDefaultGravityMagnitude;
  // Estimate |g| where the motion determines it: with the calibrated IMU model (the
  // accelerometer's scale is taken as right, and the tracker's metric accelerations with the
  // attitude's changes separate |g| from the body-frame bias; groundtruth_residuals.h derives
  // it). With the scale-misalignment model |g| is held at gravity_magnitude: the isotropic scale
  // of M_a and |g| are then told apart only by the motion's own accelerations, a tenth of g.
  bool estimate_gravity_magnitude = true;
  double max_tracker_rate_rad_s = 20.0;  // a jump faster than this between tracker samples is an outlier
  double max_tracker_speed_m_s = 10.0;   // same for position
  double outlier_threshold = 5.0;        // gate tracker residuals above this many sigma after round 1
  double dropout_factor = 1.5;           // a stamp gap > factor * nominal period is a dropout
  double irregular_fraction = 0.1;       // |gap - nominal| > fraction * nominal counts as irregular
  double min_segment_s = 2.0;            // IMU stretches between gaps shorter than this are dropped, s
  ImuModel imu_model = ImuModel::kCalibrated;
  // Score test: p below this rejects the calibrated model (1e-4: a 1 in 10,000 false alarm on a
  // truly calibrated IMU, as calibrate-imu-camera).
  double imu_model_check_p_value = 1e-4;
  // The form of the score statistic that decides: robust to time-correlated residuals (as
  // calibrate-imu-camera's), or the white one (more power against a real scale error, whose
  // smooth misfit inflates the robust form's variance, but it reads correlated noise as one).
  bool imu_model_check_robust = true;
  // The test is skipped when the motion does not excite the matrices: when any of their 15
  // entries would be estimated with a standard deviation above this (a term the data cannot
  // determine to 1% is not evidence of a scale error, and a rejection there would read other
  // misfit, e.g. from motion about one axis only, as an IMU model error).
  double max_imu_matrix_std = 0.01;
  // A scale-misalignment fit with an entry of M - I beyond this is not believed: MEMS IMUs'
  // scale and misalignment errors are specified at 0.1 % to 2 %, so a larger estimate is the
  // model absorbing other misfit (vibration, tracker errors). auto keeps the calibrated fit then;
  // an explicit scale-misalignment result is untrusted.
  double max_imu_matrix_deviation = 0.05;
  int max_iterations = 30;  // per NLS round
  // Prior tracker noise used in the first round; later rounds use values estimated from residuals.
  double tracker_position_sigma_m = 1e-3;
  double tracker_rotation_sigma_rad = 5e-3;
  // The final residuals against the noise model (data_specs/align_groundtruth_report.md, "trust");
  // exceeding any makes the result untrusted.
  double max_tracker_noise_ratio = 10.0;  // per-axis tracker residual RMS / the prior sigmas above
  double max_tracker_whitened_rms = 2.0;  // tracker residual RMS / (sqrt(3) estimated sigma); 1 if Gaussian
  double max_outlier_fraction = 0.1;      // tracker samples gated as outliers / associated
  double max_imu_chi2_per_n = 9.0;        // per IMU residual kind (gyro, accel, bias random walk)
  void Check() const;                     // throws std::invalid_argument
};

struct ImuSamples {
  std::vector<TimestampNs> t_ns;
  Eigen::Matrix<double, Eigen::Dynamic, 3> gyro;   // rad/s, body frame
  Eigen::Matrix<double, Eigen::Dynamic, 3> accel;  // m/s^2, body frame
};

struct TrackerSamples {
  std::vector<TimestampNs> t_ns;                              // tracker clock
  Eigen::Matrix<double, Eigen::Dynamic, 3> position;          // p_RS_R, m
  Eigen::Matrix<double, Eigen::Dynamic, 4> orientation_wxyz;  // q_RS (pose trackers only)
};

struct OffsetSearch {
  std::vector<double> coarse_lag_s, coarse_score;  // score: normalised correlation, higher is better
  std::vector<double> fine_lag_s, fine_score;
  double best_lag_s = 0.0;
  double best_score = 0.0;
  double second_peak_score = 0.0;  // best other local maximum of the coarse curve (ambiguity)
};

struct TrackerCleaning {
  int num_input = 0;
  int num_non_increasing = 0;     // dropped: stamp <= previous stamp
  int num_jump_outliers = 0;      // dropped before the solve: implausible jump (e.g. Vicon flip)
  int num_residual_outliers = 0;  // dropped after round 1: residual > outlier_threshold sigma
  int num_outside_imu = 0;        // not bridged by IMU samples
  int num_used = 0;
  int num_dropouts = 0;  // gaps > dropout_factor * nominal period
  double dropout_total_s = 0.0;
  double longest_dropout_s = 0.0;
  int num_irregular = 0;  // gaps off the nominal period by > irregular_fraction
  double nominal_period_s = 0.0;
  double stamp_jitter_s = 0.0;  // robust std of (gap - nominal) over regular gaps
};

// Of absolute values: rms, median, 95th percentile (numpy's interpolation) and maximum. A kind
// of residual the problem does not have (rotation for a position tracker) has count 0 and zeros.
struct ResidualStats {
  int count = 0;
  double rms = 0.0, p50 = 0.0, p95 = 0.0, max = 0.0;
};

// A stretch of IMU samples between gaps (or the ends of the tracked span).
struct ImuSegment {
  TimestampNs first_ns = 0, last_ns = 0;  // IMU stamps of its first and last sample
  int num_samples = 0;
  bool used = false;  // false: shorter than min_segment_s, dropped
};

// What the final residuals say about the fit against the noise model (CheckTrust's inputs).
struct FitCheck {
  double tracker_position_rms_per_axis_m = 0.0;  // rms of the norms / sqrt(3)
  double tracker_rotation_rms_per_axis_rad = 0.0;
  double tracker_position_whitened_rms = 0.0;  // rms / (sqrt(3) estimated sigma): 1 for Gaussian noise
  double tracker_rotation_whitened_rms = 0.0;
  double outlier_fraction = 0.0;  // residual outliers / tracker samples associated before gating
  double gyro_chi2_per_n = 0.0;   // IMU rotation rows, whitened by sensor.yaml
  double accel_chi2_per_n = 0.0;  // IMU position-velocity rows
  double bias_chi2_per_n = 0.0;   // bias random-walk rows
};

// The choice between the calibrated and the scale-misalignment IMU model.
struct ImuModelSelection {
  bool tested = false;            // the score test ran (auto only)
  double statistic = 0.0;         // white score (Lagrange multiplier) statistic g^T S^-1 g (reported only)
  double statistic_robust = 0.0;  // g^T V^-1 g, V the Newey-West variance of the score: the decision
  // ^ both chi^2 with dof on a calibrated IMU; p_value is the robust one's
  int dof = 0;
  double p_value = 1.0;   // of statistic_robust
  bool rejected = false;  // p_value < imu_model_check_p_value: the calibrated model is misspecified
  bool skipped = false;   // not tested (reason says why)
  std::string reason;     // the finding (or why skipped) in a sentence
};

struct GroundTruthResult {
  // The IMU model of the final fit, and its matrices (identity for the calibrated model) with
  // their standard deviations (zero when not estimated).
  ImuModel imu_model = ImuModel::kCalibrated;
  ImuModelSelection imu_model_selection;
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d gyro_matrix_std = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d accel_matrix_std = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d gyro_matrix_std_white = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d accel_matrix_std_white = Eigen::Matrix3d::Zero();

  // Global parameters. Every covariance and std is the correlation-robust sandwich S^-1 M S^-1
  // (Newey-West middle term over time bins of one IMU period, calib/solvers/marginal.h); the
  // *_white ones are S^-1, what independent residuals would allow.
  Rigid3d body_from_sensor;
  Eigen::Matrix<double, 6, 6> body_from_sensor_covariance = Eigen::Matrix<double, 6, 6>::Zero();
  // ^ [rotation (rad, small rotation applied on the left, body frame), translation (m)]
  Eigen::Vector3d gravity_in_tracker = Eigen::Vector3d::Zero();  // m/s^2
  // |g| of the fit (m/s^2) with its std (correlation-robust and white; zero when held at the
  // option, e.g. under the scale-misalignment model).
  bool gravity_magnitude_estimated = false;
  double gravity_magnitude = 0.0;
  double gravity_magnitude_std = 0.0;
  double gravity_magnitude_std_white = 0.0;
  double gravity_direction_std_rad = 0.0;  // sqrt of the trace of the 2-dof tilt covariance
  Eigen::Matrix<double, 6, 6> body_from_sensor_covariance_white = Eigen::Matrix<double, 6, 6>::Zero();
  double gravity_direction_std_white_rad = 0.0;
  OffsetModel offset_model = OffsetModel::kLinear;
  TimestampNs offset_reference_ns = 0;  // t_ref (tracker clock); piecewise: first knot
  double knot_spacing_s = 0.0;
  std::vector<double> offset_params;  // constant [o]; linear [o, d]; piecewise knot values
  Eigen::MatrixXd offset_cov;         // covariance of offset_params
  Eigen::MatrixXd offset_cov_white;
  // Time correlation of the residuals: the Newey-West bandwidth (s) and each stream's variance
  // inflation of a sum by its autocorrelation over it (1 when white).
  double covariance_bandwidth_s = 0.0;
  double imu_residual_autocorrelation = 1.0;  // rotation and position-velocity rows of the IMU steps
  double tracker_position_residual_autocorrelation = 1.0;
  double tracker_rotation_residual_autocorrelation = 1.0;
  double OffsetAt(TimestampNs t_sensor_ns) const;  // s
  double OffsetStdAt(TimestampNs t_sensor_ns) const;

  // Body states at the IMU stamps inside the tracked span.
  std::vector<TimestampNs> state_t_ns;
  Eigen::Matrix<double, Eigen::Dynamic, 3> p_RB, v_RB, gyro_bias, accel_bias;
  Eigen::Matrix<double, Eigen::Dynamic, 4> q_RB_wxyz;

  // Initialisation.
  OffsetSearch search;
  Eigen::Quaterniond initial_rotation_BS = Eigen::Quaterniond::Identity();
  Eigen::Vector3d initial_gyro_bias = Eigen::Vector3d::Zero();
  double angular_rate_rms_rad_s = 0.0;  // matched |w_B - bg - R_BS w_S| at the found offset

  // Residuals. IMU parts are whitened by the sensor.yaml noise model (unit variance if it is
  // right); tracker residuals are given in metres / radians and whitened by the estimated sigma.
  ResidualStats imu_rotation_whitened, imu_position_velocity_whitened, imu_bias_whitened;
  ResidualStats tracker_position_m, tracker_rotation_rad;
  double tracker_position_sigma_m = 0.0;  // estimated from the residuals (robust)
  double tracker_rotation_sigma_rad = 0.0;
  // Per used tracker sample: stamp (tracker clock), position residual norm, rotation residual.
  std::vector<TimestampNs> residual_t_ns;
  std::vector<double> residual_position_m, residual_rotation_rad;

  TrackerCleaning cleaning;
  std::vector<ImuSegment> segments;  // in time order; more than one when IMU gaps split the span
  FitCheck fit;
  int num_iterations = 0;
  double final_cost = 0.0;
  bool converged = false;
  double solve_time_s = 0.0;
  std::vector<std::pair<std::string, double>> stage_seconds;  // in the order run
  Trust trust;  // problems: the result must not be used; warnings: worth reading
  std::string BriefReport() const;
};

// Throws std::invalid_argument on inconsistent input, Interrupted when hooks.interrupted says so
// (polled between stages and once per solver iteration). hooks.progress sees every stage start
// and every solver iteration.
GroundTruthResult AlignGroundTruth(const ImuSamples& imu, const io::ImuNoise& noise,
                                   const TrackerSamples& tracker, const GroundTruthOptions& options,
                                   const RunHooks& hooks = {});

// RMS of |w_B - bg - R_BS w_S| over the tracker angular rate matched to the gyro at a given
// offset (smoothed signals as in the search, bias re-fitted): a check of a candidate R_BS (e.g.
// the shipped one) against the gyroscope, independent of the solve.
double AngularRateRms(const ImuSamples& imu, const TrackerSamples& tracker, double offset_s,
                      const Eigen::Quaterniond& rotation_BS, double smoothing_s);

// Exposed for tests: Gaussian smoothing of a uniformly sampled signal (sigma in samples),
// with the kernel renormalised at the ends.
Eigen::VectorXd GaussianSmooth(const Eigen::VectorXd& x, double sigma_samples);

}  // namespace eurocalib::solvers
