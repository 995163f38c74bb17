// Camera-IMU calibration (eurocalib calibrate-imu-camera): T_BS of each camera relative to the
// IMU (body frame B) and one time offset per camera, by continuous-time batch estimation.
//
// State (all in Ceres):
//   world_from_body(t): cumulative B-spline of order N (4 or 6) on SO(3) x R^3, world W = target
//     frame, knot spacing `knot_spacing_s`; R_WB(t), p_WB(t).
//   b_g(t), b_a(t): gyroscope and accelerometer biases, cubic R^3 splines with coarse knots and
//     the random-walk prior of the noise model between consecutive knots.
//   g_W: gravity in the target frame, g_W = target_R_gravity (0, 0, -|g|), the rotation perturbed
//     by a 2-dof tilt (calib/core/manifolds.h) and |g| estimated (with scale-misalignment only
//     the motion's accelerations separate it from the accelerometer's common scale: a larger
//     std; derived in camera_imu.cc, GravityMagnitudeEstimated).
//   Every rotation (knots, T_BS) moves on the left, R <- Exp(d) R (calib/core/manifolds.h).
//   body_from_sensor (T_BS) of the reference camera (cameras[0]); the others follow through fixed
//     cam_from_ref transforms unless refine_camera_chain, then each camera has its own T_BS.
//   d_c: time offset of camera c, t_body = t_cam + d_c (Kalibr's timeshift_cam_imu); it shifts
//     the time at which the spline is evaluated, so it is differentiated through the spline.
//   Optional IMU intrinsics (scale-misalignment, calib/imu/imu_intrinsics.h): w_meas = M_g w + b_g,
//     a_meas = M_a a + b_a; the accelerometer defines B (M_g full, M_a lower triangular, Kalibr's
//     and OpenVINS' "kalibr" convention). The corrected rates are w = M_g^-1 (w_meas - b_g).
//   Target scale s (checked, never estimated in the solution): the accelerometer sees
//     R_WB^T (s d^2p_WB/dt^2 - g_W); s != 1 when the target is s times the size target.yaml says.
//
// Residuals:
//   gyro:  (w_meas - (M_g w_B(t) + b_g(t))) / sigma_g,  w_B = (R_WB^T dR_WB/dt)^v
//   accel: (a_meas - (M_a R_WB^T (d^2p_WB/dt^2 - g_W) + b_a(t))) / sigma_a
//     sigma = noise_density / sqrt(dt_imu) (discretised white noise, dt_imu = median period)
//   bias prior: (b_{j+1} - b_j) / (random_walk * sqrt(bias_knot_spacing_s))
//   reprojection: (pi(cam_from_world(t_cam + d_c) X_W) - uv) / sigma_px with
//     cam_from_world(t) = (world_from_body(t) * body_from_sensor)^-1. By default each frame's
//     corners enter in compressed form: six residuals L^T e, e the pose difference to the frame's
//     own best pose, H = L L^T the corners' Gauss-Newton information (equal to second order;
//     camera_imu.cc); exact_reprojection uses every corner. sigma_px is the pixel noise the frames
//     show with the intrinsics held fixed; corners beyond outlier_threshold_sigma robust sigmas
//     of their frame's pose are dropped first. Reported residuals are always per corner.
//
// Initialisation: each frame's target pose and its information (pose_init.h, the compressed
// residual's H); the time offset from the normalised cross-correlation of the camera's
// angular-rate norm (from consecutive frame poses) with the interval-averaged gyroscope norm
// over +-max_time_offset_s; the camera-IMU rotation (and a gyro bias) from the matched angular
// rates by Kabsch (calib/core/kabsch.h); translation zero; the spline from the frames' body
// poses; then the trajectory alone, then everything.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/camera/camera_model.h"
#include "calib/core/constants.h"
#include "calib/core/rigid3d.h"
#include "calib/core/time.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/io/sensor_yaml.h"
#include "calib/solvers/common.h"

namespace eurocalib::solvers {

struct CameraImuCameraInput {
  std::string name;  // "cam0"
  CameraModel model;
  // cam_from_ref: this camera from the reference camera (cameras[0]); identity for cameras[0].
  // Held fixed unless refine_camera_chain (then only the initial guess).
  Rigid3d cam_from_ref;
  // Detections, one row per corner (any order): camera-clock stamps, target corner ids, pixels.
  std::vector<TimestampNs> t_ns;
  std::vector<int> corner_id;
  Eigen::MatrixX2d uv;
};

struct CameraImuInput {
  std::vector<TimestampNs> imu_t_ns;           // strictly increasing
  Eigen::MatrixX3d gyro;                       // rad/s, body frame
  Eigen::MatrixX3d accel;                      // m/s^2, body frame
  io::ImuNoise noise;                          // densities, all > 0
  std::vector<Eigen::Vector3d> target_points;  // by corner id, target frame (z = 0), m
  std::vector<CameraImuCameraInput> cameras;   // at least one
};

// imu::ImuModel; kAuto: the calibrated model, then scale-misalignment when its score test rejects
// it (and the motion excites the terms it tests, and the target scale test passes).
using imu::ImuModel;

// Calibration values given and held constant instead of estimated: the trajectory, biases and
// gravity are still solved for, so the solve's cost and residuals measure how well the data agree
// with the given calibration (a held-out check of a calibration fitted on other data; testing a
// shipped calibration against a recording). Each group is held only when given; nothing is held by
// default. Covariances and score tests are still of the solution's estimated quantities as if they
// were free, at the held values (their information on these data).
struct CameraImuHeldCalibration {
  // T_BS (body_from_sensor) of every camera, in the order of CameraImuInput::cameras; empty: estimated.
  // Unless refine_camera_chain, only cameras[0]'s is used (the others follow through cam_from_ref,
  // which the caller keeps consistent with it).
  std::vector<Rigid3d> body_from_sensor;
  // Time offset of every camera (t_body = t_cam + offset, s); empty: estimated.
  std::vector<double> time_offset_s;
  // IMU matrices w_raw = M_g w + b_g, a_raw = M_a a + b_a; only with the scale-misalignment model,
  // whose matrices they then hold (M_a lower triangular: the accelerometer defines B). The
  // calibrated model holds them at identity already.
  bool imu_matrices = false;
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();
  // Report each camera's held_step (one more marginalisation of the solver's unweighted problem);
  // false skips it where only the covariance at the held values is wanted.
  bool steps = true;
  bool empty() const { return body_from_sensor.empty() && time_offset_s.empty() && !imu_matrices; }
};

struct CameraImuOptions {
  int spline_order = 4;              // 4 (cubic) or 6 (quintic, Kalibr's)
  double knot_spacing_s = 0.02;      // pose spline knot spacing, s
  double bias_knot_spacing_s = 1.0;  // bias spline knot spacing, s
  // |g|, m/s^2: the start of its estimate, or its value when estimate_gravity_magnitude is false.
  // Default Kalibr's standard gravity.
  double gravity_magnitude = kDefaultGravityMagnitude;
  bool estimate_gravity_magnitude = true;
  double max_time_offset_s = 0.5;    // search range of the initial offset, +-s
  bool estimate_time_offset = true;  // false: offsets held at zero
  bool refine_camera_chain = false;  // estimate every camera's T_BS independently
  ImuModel imu_model = ImuModel::kCalibrated;
  bool exact_reprojection = false;       // per-corner residuals in the solve (slow); default: the
                                         // frame pose compressed to 6 residuals (see camera_imu.cc)
  int min_corners_per_frame = 8;         // frames with fewer corners are not used
  double outlier_threshold_sigma = 5.0;  // corners with |r| > this * sigma_px are dropped
  int max_iterations = 50;               // per Ceres solve
  int num_threads = 2;
  // Limits of trust: beyond these the result is flagged as not observable.
  double max_rotation_std_deg = 0.5;
  double max_translation_std_mm = 10.0;
  double max_time_offset_std_s = 0.002;
  double min_rotation_excitation_rad_s = 0.05;  // rms body rate about the weakest axis
  // Calibrated model: a score-test p-value below this is a warning (the IMU shows scale or
  // misalignment errors; 1e-4 is a 1 in 10,000 false alarm on a truly calibrated IMU).
  double imu_model_check_p_value = 1e-4;
  // The score test is skipped when the motion leaves a combination of the tested terms with a
  // standard deviation above this (dimensionless, a 1% scale error): it then cannot tell an
  // IMU error from the trajectory (rotation about one axis leaves the other axes' terms free).
  double imu_model_check_max_std = 0.01;
  // Target scale: the target is named as the wrong size when its score test rejects at
  // imu_model_check_p_value and the estimated scale is further than this from 1.
  double max_target_scale_error = 0.05;
  // Values held at given values (see CameraImuHeldCalibration); the sizes against the cameras are
  // checked by CalibrateCameraImu.
  CameraImuHeldCalibration held;
  void Check() const;  // throws std::invalid_argument
};

struct CameraImuCameraResult {
  std::string name;
  Rigid3d body_from_sensor;          // T_BS of the camera
  Rigid3d body_from_sensor_initial;  // rotation from the matched angular rates, translation zero
  // Covariance of [rotation d (R = Exp(d) R^, d in the body frame, rad), translation (m)].
  Eigen::Matrix<double, 6, 6> body_from_sensor_covariance = Eigen::Matrix<double, 6, 6>::Zero();
  // Every covariance and std is the correlation-robust one (the sandwich S^-1 M S^-1 with the
  // Newey-West middle term, calib/solvers/marginal.h); the *_white ones beside them are S^-1, what
  // the residuals would allow if they were independent.
  Eigen::Matrix<double, 6, 6> body_from_sensor_covariance_white = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Vector3d rotation_std = Eigen::Vector3d::Zero();     // per body axis, rad
  Eigen::Vector3d translation_std = Eigen::Vector3d::Zero();  // per body axis, m
  Eigen::Vector3d rotation_std_white = Eigen::Vector3d::Zero();
  Eigen::Vector3d translation_std_white = Eigen::Vector3d::Zero();
  double rotation_std_total = 0.0;     // sqrt(trace of the rotation block), rad: rms error angle
  double translation_std_total = 0.0;  // sqrt(trace of the translation block), m
  double rotation_std_total_white = 0.0, translation_std_total_white = 0.0;
  double time_offset_s = 0.0;  // t_body = t_cam + time_offset_s
  double time_offset_std_s = 0.0;
  double time_offset_std_white_s = 0.0;
  // Variance inflation of a sum of this camera's frame residuals by their autocorrelation
  // (IntegratedAutocorrelation over the covariance bandwidth; 1 for independent frames).
  double residual_autocorrelation = 1.0;
  // Held mode only (CameraImuOptions::held): the Gauss-Newton step from the held values to what
  // the data support, delta = -S^+ g, S the information of every estimated and held quantity at
  // the held values and g their gradient with the freely estimated entries zeroed (they are at
  // their optimum). [rotation d (R = Exp(d) R_held, body frame, rad), translation (m)] and the
  // offset (s); zero for a group that is not held. With body_from_sensor_covariance (the robust
  // covariance at the held values) delta_A^T P_AA^-1 delta_A is the score test of group A with
  // every other held or estimated quantity free (Neyman's C(alpha) form: the efficient score of A
  // given the others, g_A - S_AO S_OO^+ g_O, is -P_AA^-1 delta_A).
  Eigen::Matrix<double, 6, 1> held_step = Eigen::Matrix<double, 6, 1>::Zero();
  double held_time_offset_step_s = 0.0;
  double time_offset_initial_s = 0.0;    // from the cross-correlation
  double time_offset_correlation = 0.0;  // its peak normalised correlation
  double reprojection_rms_px = 0.0;      // over the inlier corners used
  double pixel_sigma_px = 0.0;           // per-axis corner noise, the weight used in the final solve
  double variance_scale = 1.0;           // of this camera's frame residuals (see CameraImuResult)
  int num_frames = 0;                    // frames used
  int num_frames_rejected = 0;           // too few corners, PnP failure or outside the IMU span
  int num_corners = 0;
  int num_outliers = 0;
  // For plots: per inlier corner, frame stamp (s since t0, camera clock) and residual (px).
  std::vector<double> residual_t_s;
  Eigen::MatrixX2d residual_px;
};

struct CameraImuResult {
  TimestampNs t0_ns = 0;  // time origin of every *_t_s array (first IMU stamp)
  std::vector<CameraImuCameraResult> cameras;
  Eigen::Vector3d gravity_in_target = Eigen::Vector3d::Zero();      // m/s^2
  Eigen::Vector2d gravity_direction_std = Eigen::Vector2d::Zero();  // of its 2-dof tilt, rad
  Eigen::Vector2d gravity_direction_std_white = Eigen::Vector2d::Zero();
  double gravity_magnitude = 0.0;            // |g| of the solution, m/s^2
  bool gravity_magnitude_estimated = false;  // false: held at options.gravity_magnitude
  double gravity_magnitude_std = 0.0;        // 0 when held
  double gravity_magnitude_std_white = 0.0;
  double gyro_sigma = 0.0;      // rad/s, discrete sample sigma used
  double accel_sigma = 0.0;     // m/s^2
  double gyro_rms_sigma = 0.0;  // residual RMS over all components, in units of sigma
  double accel_rms_sigma = 0.0;
  Eigen::Vector3d gyro_bias_mean = Eigen::Vector3d::Zero();   // rad/s
  Eigen::Vector3d accel_bias_mean = Eigen::Vector3d::Zero();  // m/s^2
  // IMU intrinsics (identity for the calibrated model) and their standard deviations.
  Eigen::Matrix3d gyro_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d accel_matrix = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d gyro_matrix_std = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d accel_matrix_std = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d gyro_matrix_std_white = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d accel_matrix_std_white = Eigen::Matrix3d::Zero();
  // Excitation: rms body angular rate (rad/s) and rms acceleration minus its mean (m/s^2) per
  // body axis over the IMU samples used.
  Eigen::Vector3d rotation_excitation_rad_s = Eigen::Vector3d::Zero();
  Eigen::Vector3d acceleration_excitation_m_s2 = Eigen::Vector3d::Zero();
  // Variance components: each sensor's information is divided by max(1, chi^2 per residual) of
  // its own residuals before the covariance is formed (camera_imu.cc, Covariance).
  double gyro_variance_scale = 1.0;
  double accel_variance_scale = 1.0;
  // Time correlation of the residuals: the Newey-West bandwidth of the covariance (s) and each IMU
  // stream's variance inflation of a sum by its autocorrelation (1 when white).
  double covariance_bandwidth_s = 0.0;
  double gyro_residual_autocorrelation = 1.0;
  double accel_residual_autocorrelation = 1.0;
  // Calibrated model only: score test statistic for the scale-misalignment terms at identity,
  // robust to time-correlated residuals (g^T V^-1 g, V the Newey-West variance of the efficient
  // score g), chi^2 with imu_model_score_dof (15) dof when the IMU needs no intrinsics; far above it, the
  // calibrated model is misspecified and T_BS may be biased by several standard deviations.
  double imu_model_score = 0.0;
  int imu_model_score_dof = 0;
  double imu_model_score_white = 0.0;          // g^T C^-1 g, the statistic if the residuals were white
  double imu_model_score_p_value = 1.0;        // P(chi^2 > score); 1 when not tested
  bool imu_model_misspecified = false;         // p < imu_model_check_p_value (then a trust warning)
  std::string imu_model_check;                 // the test's finding in a sentence (empty when not tested)
  bool imu_model_check_skipped = false;        // the motion does not excite the tested terms
  double imu_model_check_max_std = 0.0;        // std of the worst-determined tested combination
  ImuModel imu_model = ImuModel::kCalibrated;  // the model of this solution (kAuto resolved)
  // kAuto when it switched: the calibrated model's fit that the score test rejected.
  bool calibrated_fit_available = false;
  std::vector<Rigid3d> calibrated_fit_body_from_sensor;  // per camera
  double calibrated_fit_gyro_rms_sigma = 0.0, calibrated_fit_accel_rms_sigma = 0.0;
  double calibrated_fit_cost = 0.0;
  // Target scale test: score test of s = 1 (chi^2, 1 dof) with the solution's other estimated
  // quantities free, and the one-step estimate of s with its standard deviation.
  double target_scale = 1.0, target_scale_std = 0.0;
  double target_scale_score = 0.0, target_scale_p_value = 1.0;
  bool target_scale_wrong = false;  // then a trust problem naming tagSize
  std::string target_scale_check;
  // Per IMU sample used (s since t0): measured and predicted rates, biases.
  std::vector<double> imu_t_s;
  Eigen::MatrixX3d gyro_measured, gyro_predicted, accel_measured, accel_predicted;
  Eigen::MatrixX3d gyro_bias, accel_bias;
  // Solve bookkeeping.
  double spline_start_s = 0.0, spline_end_s = 0.0;
  int num_pose_knots = 0, num_bias_knots = 0;
  int num_iterations = 0;
  double final_cost = 0.0;
  std::vector<std::pair<std::string, double>> stage_seconds;  // stage name, wall time
  // problems: a quantity is not observable or the solve failed; warnings: the IMU model check.
  Trust trust;
  std::string BriefReport() const;
};

// Throws std::invalid_argument for malformed input (sizes, ordering, ids) and std::runtime_error
// when initialisation is impossible (no camera frames overlapping the IMU, no rotation).
// `hooks` are polled between stages and Ceres iterations (Interrupted stops the run) and receive
// progress (calib/solvers/common.h).
CameraImuResult CalibrateCameraImu(const CameraImuInput& input, const CameraImuOptions& options,
                                   const RunHooks& hooks = {});

// Initial time offset (t_body = t_cam + offset) by normalised cross-correlation of angular-rate
// norms, exposed for tests. cam_t_s: mid-interval stamps of consecutive camera frames (camera
// clock), cam_rate_norm: |Log(R_i^T R_i+1)| / dt, cam_dt: interval lengths. Returns the offset;
// *peak gets the correlation at it. threads: workers over the candidate offsets (the result does
// not depend on them).
double EstimateTimeOffsetByCorrelation(const std::vector<double>& imu_t_s, const Eigen::MatrixX3d& gyro,
                                       const std::vector<double>& cam_t_s, const std::vector<double>& cam_dt,
                                       const std::vector<double>& cam_rate_norm, double max_offset_s,
                                       double* peak, int threads = 1);

}  // namespace eurocalib::solvers
