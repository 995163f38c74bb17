// What the camera-IMU solver's files share (camera_imu.cc: the entry point, the stages in order
// and the trust; camera_imu_problem.cc: the frames, the initialisation and the least-squares
// problem, the one file that instantiates the autodiff residuals; camera_imu_solve.cc: the solve
// rounds and the solution's residuals; camera_imu_covariance.cc: the covariance, the score tests
// and the IMU model's choice). Solver<N> is declared here and its members are defined in those
// files, each explicitly instantiating, for the two spline orders CalibrateCameraImu runs, the
// members the others call.
#pragma once

#include <array>
#include <map>
#include <string>
#include <vector>

#include <ceres/problem.h>
#include <ceres/solver.h>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/core/constants.h"
#include "calib/core/rigid3d.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/solvers/camera_imu.h"
#include "calib/solvers/camera_imu_residuals.h"
#include "calib/solvers/common.h"
#include "calib/solvers/marginal.h"
#include "calib/spline/bspline.h"

namespace eurocalib::solvers::camera_imu_internal {

// ---------------------------------------------------------------------------------------------
struct FrameObs {
  double t_cam = 0.0;  // s since t0, camera clock
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> uv;
  Rigid3d cam_from_target;                  // the frame's own best pose (fixed intrinsics)
  Eigen::Matrix<double, 6, 6> information;  // J^T J of the pixel residuals in e at that pose (1 px)
  double sum_sq_px = 0.0;                   // residual sum of squares at that pose
};

inline Eigen::Quaterniond QuatFromXyzw(const double* q) { return Eigen::Quaterniond(q[3], q[0], q[1], q[2]); }

struct CameraState {
  std::vector<FrameObs> frames;
  int rejected = 0;
  double offset = 0.0;  // s, t_body = t_cam + offset
  double offset_initial = 0.0;
  double correlation = 0.0;
  double pixel_sigma_px = 1.0;
  int outliers = 0;
  int corners = 0;
  Eigen::Quaterniond q_bc_init = Eigen::Quaterniond::Identity();
  // Extrinsic block (used for cameras[0], and for every camera with refine_camera_chain).
  double q[4] = {0, 0, 0, 1};  // body_from_cam rotation, x y z w
  double t[3] = {0, 0, 0};
};

// ---------------------------------------------------------------------------------------------
// Residual layout. BuildProblem adds the residual blocks of each sensor in turn and returns
// where their rows fall in the stacked residual vector, and which parameter blocks the
// covariance marginalises and keeps, so that nothing downstream depends on the order it used.

// `count` runs of `width` rows, run k starting at row first + k * stride.
struct ResidualRows {
  long first = 0, count = 0, stride = 0, width = 0;
  static ResidualRows Range(long begin, long end) { return {begin, 1, end - begin, end - begin}; }
  long size() const { return count * width; }
  double SquaredNorm(const Eigen::VectorXd& r) const {
    double s = 0.0;
    for (long k = 0; k < count; ++k) s += r.segment(first + k * stride, width).squaredNorm();
    return s;
  }
  void Fill(double value, Eigen::VectorXd* v) const {
    for (long k = 0; k < count; ++k) v->segment(first + k * stride, width).setConstant(value);
  }
};

struct ProblemLayout {
  ResidualRows gyro, accel;           // one 6-row block per IMU sample: 3 gyro rows, then 3 accel rows
  ResidualRows bias_prior;            // the bias random walk between knots
  std::vector<ResidualRows> cameras;  // each camera's frames (6 rows each, or 2 per corner)
  long num_rows = 0;
  std::vector<double> row_time;   // per row, s since t0 (body clock): the covariance's time bins
  std::vector<double*> nuisance;  // trajectory and biases: marginalised in the covariance
  std::vector<double*> interest;  // T_BS blocks, estimated offsets, gravity, [M_g, M_a]
};

// What BuildProblem builds.
struct ProblemSpec {
  bool refine_extrinsics = true;   // false: T_BS, offsets and IMU matrices held (trajectory stage)
  bool imu_matrices = false;       // M_g, M_a and the target scale in the problem (estimated, or at
                                   // identity to score)
  bool imu_matrices_free = true;   // false: M_g, M_a held (at identity, the calibrated model)
  bool target_scale_free = false;  // the target scale variable (scored in the covariance problem;
                                   // estimated only to name a target of the wrong size)
  bool hold_given = true;          // options.held values constant (the covariance problem frees them
                                   // to state their information at the held values)
};

// The information of the interest blocks with the nuisance blocks eliminated, and the gradient
// J^T W r in their columns, after the variance scales.
template <int N>
class Solver {
 public:
  static constexpr int kKnots = FrameGeometry<N>::kKnots;
  Solver(const CameraImuInput& in, const CameraImuOptions& opt, const RunHooks& hooks)
      : in_(in), opt_(opt), hooks_(hooks), timer_(hooks, kNumStages) {}
  CameraImuResult Run();

 private:
  // The plan as far as it is known at the start; a second solve (kAuto) or the target-scale solve
  // adds stages when the covariance stage decides on them (StageTimer::Replan).
  static constexpr int kNumStages = 6;
  void LoadFrames();
  void InitialiseTimeAndRotation();
  void InitialiseSpline();
  ProblemLayout BuildProblem(ceres::Problem* problem, const ProblemSpec& spec);
  void AddParameterBlocks(ceres::Problem* problem, const ProblemSpec& spec, ProblemLayout* layout);
  bool GravityMagnitudeEstimated() const;
  void AddImuResiduals(ceres::Problem* problem, bool imu_matrices, ProblemLayout* layout);
  void AddBiasPrior(ceres::Problem* problem, ProblemLayout* layout);
  ResidualRows AddFrameResiduals(ceres::Problem* problem, size_t c, long* num_rows);
  ceres::Solver::Summary Solve(bool refine_extrinsics);
  double* QBlock(size_t c) { return cams_[opt_.refine_camera_chain ? c : 0].q; }
  double* TBlock(size_t c) { return cams_[opt_.refine_camera_chain ? c : 0].t; }
  Rigid3d RefFromCam(size_t c) const {
    if (opt_.refine_camera_chain) return Rigid3d();
    Rigid3d r = in_.cameras[c].cam_from_ref.Inverse();
    r.translation *= chain_scale_;
    return r;
  }
  Rigid3d BodyFromCam(size_t c) {
    const double* t = TBlock(c);
    return Rigid3d(QuatFromXyzw(QBlock(c)), Eigen::Vector3d(t[0], t[1], t[2])) * RefFromCam(c);
  }
  FrameGeometry<N> Geometry(size_t c, const FrameObs& f) const;
  void FrameBlocks(size_t c, const FrameGeometry<N>& g, std::vector<double*>* blocks);
  void Finish();
  void Covariance();
  // Held mode: each camera's held_step (camera_imu.h), the Gauss-Newton step in the `kept` blocks.
  void HeldSteps(ceres::Problem* problem, const ProblemLayout& layout, const std::vector<double*>& kept);
  void ResidualCorrelation(const MarginalInformation& m, const ProblemLayout& layout);
  MarginalInformation Marginalise(ceres::Problem* problem, const ProblemLayout& layout);
  // Sets the variance scales of the result; returns the row weights.
  Eigen::VectorXd VarianceScales(const ProblemLayout& layout, const Eigen::VectorXd& r);
  // Score test of `tested` at their current values with `others` free: statistic
  // g^T C^-1 g with C the information of `tested` with `others` eliminated (pseudo-inverse of
  // theirs: directions they leave undetermined drop out), the Gauss-Newton step -C^-1 g and C;
  // `statistic` is the robust form g^T V^-1 g, V the Newey-West variance of the tested efficient
  // score (Marginalise), `statistic_white` the form that takes the residuals as independent.
  struct Score {
    double statistic = 0.0;
    double statistic_white = 0.0;
    Eigen::MatrixXd variance;  // V
    Eigen::VectorXd step;
    Eigen::MatrixXd information;
  };
  Score ScoreOf(const MarginalInformation& m, const std::vector<double*>& tested,
                const std::vector<double*>& others) const;
  void ImuModelTest(const MarginalInformation& m, const std::vector<double*>& estimated);
  void TargetScaleTest(const MarginalInformation& m, const std::vector<double*>& estimated);
  std::string TargetScaleMessage() const;
  void CheckObservability();
  // Covariance of `blocks` (their columns renumbered in *column), unobservable directions
  // reported as problems.
  Eigen::MatrixXd InvertInformation(const MarginalInformation& m, const std::vector<double*>& blocks,
                                    std::map<const double*, int>* column);
  void StoreCovariance(const Eigen::MatrixXd& cov, const std::map<const double*, int>& column);

  const CameraImuInput& in_;
  const CameraImuOptions& opt_;
  const RunHooks& hooks_;
  StageTimer timer_;
  CameraImuResult result_;
  std::vector<double> imu_t_;  // s since t0
  double imu_dt_ = 0.005;
  std::vector<CameraState> cams_;
  KnotGrid grid_, bias_grid_;
  std::vector<std::array<double, 4>> rot_;  // world_from_body, x y z w
  std::vector<std::array<double, 3>> pos_;
  std::vector<std::array<double, 3>> bg_, ba_;
  Eigen::Vector3d gyro_bias_init_ = Eigen::Vector3d::Zero();
  double gravity_[4] = {0, 0, 0, 1};  // target_R_gravity (x y z w): g_W = R (0, 0, -|g|)
  double gravity_magnitude_[1] = {kDefaultGravityMagnitude};  // |g|, m/s^2 (options.gravity_magnitude)
  std::array<double, 9> mg_ = imu::IdentityParams(kShapes.gyro);
  std::array<double, 9> ma_ = imu::IdentityParams(kShapes.accel);
  double target_scale_[1] = {1.0};
  bool estimate_target_scale_ = false;  // Solve with the target scale free
  double chain_scale_ = 1.0;            // the camera chain's translations in target units (1 / target scale)
  ImuModel model_ = ImuModel::kCalibrated;  // of the current solve (kAuto starts calibrated)
  int imu_first_ = 0, imu_last_ = -1;       // IMU samples inside the spline
  double sigma_g_ = 0.0, sigma_a_ = 0.0;
};

}  // namespace eurocalib::solvers::camera_imu_internal
