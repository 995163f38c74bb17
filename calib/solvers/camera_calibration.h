// Joint calibration of the intrinsics of every camera of a rig and of the camera-to-cam0
// transforms, from corners of a planar target (`eurocalib calibrate-cameras`).
//
// Unknowns: intrinsics K_c of every camera (CameraModel layout, 8 numbers), cam_from_cam0_c for
// c >= 1, and one target pose cam0_from_target_f per frame f (frames are matched across cameras
// by identical timestamps; a frame seen by camera c only is still a frame of the joint problem,
// so it informs K_c). Residuals (calib/camera/reprojection_cost.h):
//   r_{c,f,j} = pi(K_c, cam_from_cam0_c * cam0_from_target_f * X_j) - uv_{c,f,j}      [px]
//
// Pipeline, needing no user guess:
//  1. Focal lengths from the homographies of the target views (Zhang 2000 with the principal point
//     at the image centre and zero skew, as OpenCV's initIntrinsicParams2D): for H ~ K [r1 r2 t],
//     r1.r2 = 0 and |r1| = |r2| are linear in (1/fu^2, 1/fv^2); partial views are fine. When the
//     views are too close to fronto-parallel for that, a sweep over focal lengths picks the one
//     with the smallest median PnP residual.
//  2. Per camera: PnP (calib/solvers/pose_init.h) on a subset of frames, then intrinsics + poses
//     by Ceres with a Huber loss; then PnP of every frame with the refined intrinsics.
//  3. cam_from_cam0 from the frames both cameras saw (the medoid of the per-frame estimates).
//  4. The joint problem with a Huber loss (camera_calibration_bundle.h: Levenberg-Marquardt on
//     per-frame normal equations, the poses eliminated frame by frame); an outlier pass drops
//     corners whose residual norm exceeds outlier_sigmas robust standard deviations (MAD) and
//     frames left with too few corners; then the joint problem again with a plain squared loss
//     on the inliers, so that the covariance below is that of the least-squares estimate.
//  5. Covariance of the intrinsics and extrinsics: sigma^2 (J^T J)^-1 with the target poses
//     eliminated by the Schur complement (S = U - sum_f W_f V_f^-1 W_f^T), sigma^2 the residual
//     variance SSR / (2N - P). Extrinsic rotations are solved on the left-perturbation manifold
//     (calib/core/manifolds.h, R = Exp(phi) R^), so the covariance is that of the rotation vector
//     phi: rad, in camera c.
//  6. Projection uncertainty over each imager (mrcal's method, mrcal/uncertainty.org): a pixel q
//     of camera c is unprojected to the point p_c at distance d along its ray (d = the median
//     distance from camera c to the observed corners of its frames). The point is tied to the
//     frames, not to the arbitrary cam0 frame: x_f = cam0_from_target_f^-1 p_0 in every used frame
//     f, and the re-estimated projection is
//       q'(b) = pi(K_c, cam_from_cam0_c * (1/F) sum_f cam0_from_target_f * x_f)
//     over the full parameter vector b (intrinsics, extrinsics and every target pose). With the
//     Gauss-Newton covariance sigma^2 H^-1, H = [U W; W^T V] (V block-diagonal over the frames)
//     and S = U - W V^-1 W^T, the blocks of H^-1 give
//       Var(q) = (J_g - B) sigma^2 S^-1 (J_g - B)^T + sigma^2 sum_f A_f V_f^-1 A_f^T,
//       B = sum_f A_f V_f^-1 W_f^T,
//     J_g = dq/d(globals), A_f = dq/d pose_f. The map holds sqrt(trace Var(q)), the RMS of the
//     2-D projection error |q^ - q| (mrcal plots the worst direction, sqrt(lambda_max), which is
//     between 1/sqrt(2) and 1 times this). A second map is of points at infinity (the limit
//     d -> inf, evaluated at 1e6 d: the translations drop out), the counterpart of a projection
//     difference with the implied rotation fitted (calib/eval/projection_diff.h); it is larger
//     where a change of focal length that the target distances absorb at d shows at infinity.
//     The frame-tied uncertainty is that of a comparison in which the rotation between two
//     calibrations is free (mrcal's, compare's fitted projection difference): a principal-point
//     shift that the target poses absorb as a rotation does not count in it. A third map is of the
//     intrinsics alone, the counterpart of swapping one camera's intrinsics for another's with
//     the rays held in the camera (compare's intrinsics-only difference, no rotation fitted):
//       q'(K) = pi(K, p_c),  p_c = d unproject(K^, q),  Var(q) = J_k Sigma_KK J_k^T,
//     J_k = d pi / dK at (K^, p_c), Sigma_KK the marginal 8x8 covariance block of K_c (the target
//     poses and extrinsics already eliminated). A central camera projects every point of a ray to
//     the same pixel, so this map is the same at the observed distance and at infinity; it is
//     larger than the frame-tied one wherever the principal point's uncertainty dominates.
//  7. Degeneracy: too few frames, poor image coverage, a near-singular S (after scaling to a unit
//     diagonal) or too large a relative focal-length uncertainty are listed in `trust.problems`.
//
// Deterministic: every Ceres solve (stage 2) runs on one thread, the joint solves (stage 4,
// camera_calibration_bundle.h) sum their frames' normal equations in a fixed order whatever
// thread evaluated them, and every loop has a fixed order (the cameras are initialised on
// parallel threads, each on its own data and problems), so the result does not depend on the
// machine's thread count.
#pragma once

#include <array>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "calib/camera/camera_model.h"
#include "calib/core/rigid3d.h"
#include "calib/core/time.h"
#include "calib/io/csv.h"
#include "calib/solvers/common.h"

namespace eurocalib::solvers {

struct CameraCalibrationOptions {
  CameraModelType model = CameraModelType::kPinholeRadtan;
  int min_corners_per_frame = 8;         // frames with fewer corners (after outliers) are not used
  int min_frames = 5;                    // per camera; fewer -> a problem is reported
  int min_shared_frames = 3;             // frames seen by cam0 and camera c, for cam_from_cam0
  int max_init_frames = 80;              // frames (evenly spread) used for the per-camera stage 2
  double huber_px = 1.0;                 // Huber loss scale of the robust solves, px
  double outlier_sigmas = 5.0;           // outlier when |r| > outlier_sigmas * 1.4826 * MAD(|r|)...
  double outlier_min_px = 1.0;           // ...and |r| > this, px (keeps clean data untouched)
  double max_pose_rms_px = 20.0;         // PnP of a frame with a larger RMS drops the frame, px
  int coverage_grid = 10;                // coverage = occupied cells of a grid x grid image partition
  double min_coverage = 0.3;             // fraction of cells with an inlier corner; less -> problem
  double min_scaled_rcond = 1e-12;       // min/max eigenvalue of the unit-diagonal S; less -> problem
  double max_relative_focal_std = 0.02;  // std(fu)/fu above this -> problem
  int max_iterations = 100;              // per Ceres solve
  int uncertainty_grid_width = 60;       // grid points across the imager of the uncertainty map (mrcal's)
  void Check() const;                    // throws std::invalid_argument
};

// One camera's observations: corners of the target, one row per corner (io::Detections layout).
struct CameraObservations {
  std::string name;           // "cam0", ...
  int width = 0;              // px
  int height = 0;             // px
  io::Detections detections;  // t_ns, corner_id, uv
};

struct CameraCalibrationStats {
  double reprojection_rms_px = 0.0;  // over inlier corners, sqrt(mean |r|^2)
  int frames_used = 0;
  int frames_rejected = 0;  // frames with corners that the solve could not use
  int corners_used = 0;
  int corners_rejected = 0;                               // outliers plus corners of rejected frames
  double coverage = 0.0;                                  // fraction of grid cells holding an inlier corner
  std::array<double, kNumCameraParams> intrinsics_std{};  // fu fv cu cv d0..d3
};

// Projection uncertainty of one camera over a grid of its imager (step 6 above).
struct ProjectionUncertainty {
  double distance_m = std::numeric_limits<double>::quiet_NaN();  // of the points along each ray
  Eigen::VectorXd grid_u;  // px, columns (0 .. width-1), the grid of calib/eval/projection_diff.h
  Eigen::VectorXd grid_v;  // px, rows (0 .. height-1)
  Eigen::MatrixXd std_px;  // (row, col): sqrt(trace Var(q)), px; NaN where q does not unproject
  // Over the finite grid points; NaN when none.
  double median_px = std::numeric_limits<double>::quiet_NaN();
  double p95_px = std::numeric_limits<double>::quiet_NaN();
  double max_px = std::numeric_limits<double>::quiet_NaN();
};

// One camera of the calibrated rig.
struct CalibratedCamera {
  std::string name;
  CameraModel model;
  Rigid3d cam_from_cam0;  // identity for cam0
  // Per axis: the rotation vector phi of cam_from_cam0 = Exp(phi) * estimate (rad, in this camera)
  // and the translation (m); zero for cam0, NaN when the covariance was not computed.
  Eigen::Vector3d rotation_std = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  Eigen::Vector3d translation_std = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  CameraCalibrationStats stats;
  ProjectionUncertainty projection_uncertainty;           // empty grid when the covariance was not computed
  ProjectionUncertainty projection_uncertainty_infinity;  // the same of points at infinity (distance inf)
  // Of the intrinsics alone (step 6: J_k Sigma_KK J_k^T, rays held in the camera, no rotation
  // fitted); distance_m inf, as the map does not depend on the distance.
  ProjectionUncertainty projection_uncertainty_intrinsics_only;
};

struct CameraCalibrationResult {
  std::vector<CalibratedCamera> cameras;  // in input order; cameras[0] is the reference
  // Covariance of [K_0 (8), ..., K_{C-1} (8), (rot 3, trans 3) for c = 1..C-1], rot the rotation
  // vector phi of cam_from_cam0 = Exp(phi) * estimate (rad), trans in m.
  Eigen::MatrixXd covariance;
  double scaled_rcond = 0.0;       // degeneracy measure of S (see options)
  double residual_sigma_px = 0.0;  // sqrt(SSR / (2N - P)) per residual component

  // Frames of the joint problem (sorted by time) and their target poses.
  std::vector<TimestampNs> frame_t_ns;
  std::vector<Rigid3d> cam0_from_target;  // per frame (meaningless for unused frames)
  std::vector<bool> frame_used;

  // Every input corner, in input order per camera concatenated over cameras.
  std::vector<int> obs_camera;
  std::vector<TimestampNs> obs_t_ns;
  std::vector<int> obs_corner_id;
  Eigen::MatrixX2d obs_uv;
  Eigen::MatrixX2d obs_residual;  // predicted - observed, px; NaN when not evaluated
  std::vector<bool> obs_inlier;

  int solver_iterations = 0;  // summed over the solves, iteration 0 of each included
  double solve_seconds = 0.0;
  std::vector<std::pair<std::string, double>> stage_seconds;  // wall time of each stage
  Trust trust;  // degeneracy findings (problems); usable() when none
  std::string BriefReport() const;
};

// target_points[id] is corner id's point in the target frame (z = 0). Throws
// std::invalid_argument for malformed input (unknown corner ids, no cameras, a camera without
// size). A calibration that ran but cannot be trusted comes back with `trust.problems` filled.
// `hooks` are polled between stages and Ceres iterations (Interrupted stops the run) and receive
// progress (calib/solvers/common.h).
CameraCalibrationResult CalibrateCameras(const std::vector<CameraObservations>& cameras,
                                         const std::vector<Eigen::Vector3d>& target_points,
                                         const CameraCalibrationOptions& options, const RunHooks& hooks = {});

// Focal lengths (fu, fv) from target homographies with the principal point at (cu, cv) and zero
// skew (stage 1 above). Returns false when the views do not determine them.
bool FocalFromHomographies(const std::vector<Eigen::Matrix3d>& homographies, double cu, double cv, double* fu,
                           double* fv);

}  // namespace eurocalib::solvers
