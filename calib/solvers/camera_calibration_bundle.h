// The joint problem of calibrate-cameras (camera_calibration.h, stages 4 and 5) solved without a
// Jacobian matrix: Levenberg-Marquardt on per-frame normal equations with the target poses
// eliminated (internal to camera_calibration.cc).
//
// Unknowns: the global columns y = [K_0 (8), ..., K_{C-1} (8), (phi_c 3, t_c 3) for c >= 1]
// (the covariance's layout: phi_c the left rotation vector of cam_from_cam0_c, R = Exp(phi) R^)
// and one target pose p_f = [w_f (angle-axis), t_f] per frame. Every residual (one corner of one
// camera in one frame, FrameTargetReprojectionCost: Huber-robustified per corner when asked) touches
// y and one p_f only, so with J the tangent Jacobian
//   H = J^T J = [U  W; W^T  V],  V = diag(V_f) (6x6 blocks),  W = [W_f] (G x 6 per frame),
// and the gradient g = J^T r = [g_y; g_f]. Each frame's corners give U_f, W_f, V_f, g_f at once
// (the rows of J are formed a camera block at a time, a few hundred rows, and dropped), so memory
// is O(F G) however many corners; Ceres' DENSE_SCHUR keeps the whole J, 120 MB and a memory-bound
// pass per iteration on imu_april. A step (H + mu D) d = -g, D = diag(H) clamped to [1e-6, 1e32],
// eliminates the poses frame by frame:
//   S = U + mu D_y - sum_f W_f (V_f + mu D_f)^-1 W_f^T,   S d_y = -g_y + sum_f W_f (V_f + mu D_f)^-1 g_f,
//   d_f = -(V_f + mu D_f)^-1 (g_f + W_f^T d_y).
// Frames are evaluated in chunks on every core (RunOrdered, the calling thread as worker 0); each
// frame's blocks are computed on one thread in corner order and the chunk sums are added in
// chunk order on the calling thread, so every bit of the result is the same whatever the number
// of threads.
//
// The minimiser is Levenberg-Marquardt as Ceres runs it (levenberg_marquardt.h). Ceres scales the columns of
// J (Jacobi scaling) before the same damped step; the scaling cancels in (H + mu diag H) unless a diagonal is
// clamped, so the steps are Ceres' up to rounding and the minimum is the same.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/camera/camera_model.h"
#include "calib/camera/reprojection_cost.h"
#include "calib/solvers/common.h"
#include "calib/solvers/levenberg_marquardt.h"

namespace eurocalib::solvers::camera_ba {

// The corners camera `camera` saw in frame `frame` (an index into BundleParameters::poses).
struct Block {
  int camera = 0;
  int frame = 0;
  std::vector<reprojection_internal::Observation> corners;
};

// The blocks' values, updated in place: intrinsics[c] (8), rotation[c] (Eigen quaternion x y z w)
// and translation[c] (3) of cam_from_cam0 for c >= 1 (entry 0 unused), poses[f] (6).
struct BundleParameters {
  std::vector<double*> intrinsics, rotation, translation, poses;
};

struct BundleOptions {
  double huber_px = 0.0;  // <= 0: squared loss
  int num_threads = 0;    // 0: every core; the result is the same bits for any count
  // Iterations, function, gradient and parameter tolerances, first trust region radius.
  LevenbergMarquardtOptions lm = {100, 1e-10, 1e-12, 1e-10, 1e4};
};

struct BundleSummary {
  int iterations = 0;  // as Ceres counts them, iteration 0 (the start) included
  double initial_cost = 0.0, final_cost = 0.0;
  bool failed = false;  // the cost is not finite at the start (Ceres: no usable solution)
  std::string message;
};

// J^T J and the cost at the returned point, in the layout above: the covariance's ingredients.
struct NormalEquations {
  Eigen::MatrixXd U;            // G x G
  std::vector<int> frames;      // the poses (indices into BundleParameters::poses) of V and W, in order
  Eigen::MatrixXd V;            // 6 x 6F: V_k in columns 6k..6k+5
  Eigen::MatrixXd W;            // G x 6F: W_k likewise
  double cost = 0.0;            // 1/2 sum of the squared (robustified) residuals
  long long num_residuals = 0;  // residual components (2 per corner)
};

// Levenberg-Marquardt from the parameters' current values (left at the best point). Reports
// every iteration (0: the start) as progress of `stage` and polls the interrupt (throws
// Interrupted). Every frame in `blocks` must have a pose; a camera or frame without blocks keeps
// its values. `at_solution`, when given and the solve did not fail, receives the normal
// equations of the returned point.
BundleSummary SolveBundle(CameraModelType model, int num_cameras, const std::vector<Block>& blocks,
                          const BundleParameters& parameters, const BundleOptions& options,
                          const RunHooks& hooks, const Progress* stage,
                          NormalEquations* at_solution = nullptr);

}  // namespace eurocalib::solvers::camera_ba
