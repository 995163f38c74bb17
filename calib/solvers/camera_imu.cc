#include "calib/solvers/camera_imu.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <numeric>
#include <optional>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <ceres/dynamic_autodiff_cost_function.h>
#include <ceres/manifold.h>
#include <Eigen/Eigenvalues>

#include "calib/core/constants.h"
#include "calib/core/kabsch.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/imu/imu_noise.h"
#include "calib/solvers/camera_imu_residuals.h"
#include "calib/solvers/marginal.h"
#include "calib/solvers/pose_init.h"
#include "calib/spline/bspline.h"

namespace eurocalib::solvers {

void CameraImuOptions::Check() const {
  auto fail = [](const std::string& m) { throw std::invalid_argument("CameraImuOptions: " + m); };
  if (spline_order != 4 && spline_order != 6) fail("spline_order must be 4 or 6");
  if (!(knot_spacing_s > 0.0 && knot_spacing_s <= 1.0)) fail("knot_spacing_s must be in (0, 1] s");
  if (!(bias_knot_spacing_s >= knot_spacing_s)) fail("bias_knot_spacing_s must be >= knot_spacing_s");
  if (!(gravity_magnitude > 0.0)) fail("gravity_magnitude must be > 0");
  if (!(max_time_offset_s >= 0.0 && max_time_offset_s <= 5.0)) fail("max_time_offset_s must be in [0, 5] s");
  if (min_corners_per_frame < 4) fail("min_corners_per_frame must be >= 4");
  if (!(outlier_threshold_sigma > 1.0)) fail("outlier_threshold_sigma must be > 1");
  if (max_iterations < 1) fail("max_iterations must be >= 1");
  if (num_threads < 1) fail("num_threads must be >= 1");
  if (!(imu_model_check_p_value > 0.0 && imu_model_check_p_value < 1.0))
    fail("imu_model_check_p_value must be in (0, 1)");
  if (!(imu_model_check_max_std > 0.0)) fail("imu_model_check_max_std must be > 0");
  if (!(max_target_scale_error > 0.0)) fail("max_target_scale_error must be > 0");
  for (const Rigid3d& T : held.body_from_sensor) {
    if (!T.translation.allFinite() || !T.rotation.coeffs().allFinite() ||
        std::abs(T.rotation.norm() - 1.0) > 1e-6) {
      fail("held.body_from_sensor must be finite rigid transforms (unit rotation)");
    }
  }
  for (double d : held.time_offset_s) {
    if (!std::isfinite(d)) fail("held.time_offset_s must be finite");
  }
  if (!held.time_offset_s.empty() && !estimate_time_offset) {
    fail("held.time_offset_s given while estimate_time_offset is false (the offsets are then held at zero)");
  }
  if (held.imu_matrices) {
    if (imu_model != ImuModel::kScaleMisalignment) {
      fail(
          "held.imu_matrices needs imu_model scale-misalignment (the calibrated model holds them at "
          "identity)");
    }
    for (const Eigen::Matrix3d* M : {&held.gyro_matrix, &held.accel_matrix}) {
      if (!M->allFinite() || !(std::abs(M->determinant()) > 1e-6))
        fail("held IMU matrices must be finite and invertible");
    }
    if (held.accel_matrix(0, 1) != 0.0 || held.accel_matrix(0, 2) != 0.0 || held.accel_matrix(1, 2) != 0.0) {
      fail("held.accel_matrix must be lower triangular (the accelerometer defines the body frame)");
    }
  }
}

namespace {

using namespace camera_imu_internal;
using so3::Quat;
using so3::Vec3;
using spline::KnotGrid;
using stats::Median;

constexpr int kStride = 25;

// ---------------------------------------------------------------------------------------------
// Gyroscope integral for interval averages: G(t) = int_{t_0}^{t} w dt (trapezoid, linear
// between samples); mean rate over [a, b] = (G(b) - G(a)) / (b - a). Averaging over the camera
// interval matches what a rotation between two frames measures and suppresses gyro noise.
class GyroIntegral {
 public:
  GyroIntegral(const std::vector<double>& t, const Eigen::MatrixX3d& w) : t_(t), g_(t.size(), 3) {
    g_.row(0).setZero();
    for (size_t i = 1; i < t.size(); ++i) {
      g_.row(i) = g_.row(i - 1) + 0.5 * (t[i] - t[i - 1]) * (w.row(i) + w.row(i - 1));
    }
  }
  double begin() const { return t_.front(); }
  double end() const { return t_.back(); }
  Eigen::Vector3d At(double t) const {
    auto it = std::upper_bound(t_.begin(), t_.end(), t);
    size_t i = std::clamp<size_t>(static_cast<size_t>(it - t_.begin()), 1, t_.size() - 1);
    const double a = (t - t_[i - 1]) / (t_[i] - t_[i - 1]);
    return ((1.0 - a) * g_.row(i - 1) + a * g_.row(i)).transpose();
  }
  bool Mean(double a, double b, Eigen::Vector3d* mean) const {
    if (a < begin() || b > end() || b <= a) return false;
    *mean = (At(b) - At(a)) / (b - a);
    return true;
  }

 private:
  const std::vector<double>& t_;
  Eigen::MatrixX3d g_;
};

// ---------------------------------------------------------------------------------------------
struct FrameObs {
  double t_cam = 0.0;  // s since t0, camera clock
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> uv;
  Rigid3d cam_from_target;                  // the frame's own best pose (fixed intrinsics)
  Eigen::Matrix<double, 6, 6> information;  // J^T J of the pixel residuals in e at that pose (1 px)
  double sum_sq_px = 0.0;                   // residual sum of squares at that pose
};

// A frame's own best pose with the intrinsics fixed, from the one target-pose estimator
// (pose_init.h), on the corners that unproject (the others are dropped from the frame). Fills
// cam_from_target, information and sum_sq_px; false when there is no pose within 10 px RMS
// (worse is a wrong detection or a wrong PnP branch, not noise).
bool EstimateFramePose(const CameraModel& model, int min_corners, FrameObs* f) {
  if (static_cast<int>(f->points.size()) < min_corners) return false;
  PlanarPoseOptions options;
  options.min_points = min_corners;
  options.max_rms_px = 10.0;
  const std::optional<PlanarPose> pose = EstimatePlanarTargetPose(model, f->uv, f->points, options);
  if (!pose) return false;
  if (pose->used.size() != f->points.size()) {
    std::vector<Eigen::Vector3d> points;
    std::vector<Eigen::Vector2d> uv;
    for (int i : pose->used) points.push_back(f->points[i]), uv.push_back(f->uv[i]);
    f->points = std::move(points);
    f->uv = std::move(uv);
  }
  f->cam_from_target = pose->cam_from_target;
  f->information = pose->information;
  f->sum_sq_px = pose->rms_px * pose->rms_px * pose->num_points;
  return true;
}

Eigen::Quaterniond QuatFromXyzw(const double* q) { return Eigen::Quaterniond(q[3], q[0], q[1], q[2]); }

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

template <int N>
void Solver<N>::LoadFrames() {
  const TimestampNs t0 = in_.imu_t_ns.front();
  cams_.resize(in_.cameras.size());
  for (size_t c = 0; c < in_.cameras.size(); ++c) {
    const auto& cam = in_.cameras[c];
    auto& cs = cams_[c];
    std::map<TimestampNs, std::vector<int>> rows;
    for (size_t i = 0; i < cam.t_ns.size(); ++i) rows[cam.t_ns[i]].push_back(static_cast<int>(i));
    for (const auto& [t_ns, idx] : rows) {
      FrameObs f;
      f.t_cam = SecondsSince(t_ns, t0);
      for (int i : idx) {
        f.points.push_back(in_.target_points[cam.corner_id[i]]);
        f.uv.push_back(cam.uv.row(i).transpose());
      }
      if (!EstimateFramePose(cam.model, opt_.min_corners_per_frame, &f)) {
        ++cs.rejected;
        continue;
      }
      cs.frames.push_back(std::move(f));
    }
    // Outlier corners: beyond outlier_threshold_sigma of the camera's robust pixel sigma
    // (ZeroMadSigma of the residual components), then refine those frames again.
    std::vector<double> comps;
    for (const auto& f : cs.frames) {
      for (size_t k = 0; k < f.points.size(); ++k) {
        Eigen::Vector2d pred;
        cam.model.Project(f.cam_from_target * f.points[k], &pred);
        comps.push_back(pred.x() - f.uv[k].x());
        comps.push_back(pred.y() - f.uv[k].y());
      }
    }
    const double robust_sigma = std::max(stats::ZeroMadSigma(comps), 1e-3);
    const double limit = opt_.outlier_threshold_sigma * robust_sigma;
    std::vector<FrameObs> kept;
    double sum_sq = 0.0;
    long dof = 0;
    for (auto& f : cs.frames) {
      FrameObs g;
      g.t_cam = f.t_cam;
      for (size_t k = 0; k < f.points.size(); ++k) {
        Eigen::Vector2d pred;
        cam.model.Project(f.cam_from_target * f.points[k], &pred);
        if ((pred - f.uv[k]).cwiseAbs().maxCoeff() > limit) {
          ++cs.outliers;
          continue;
        }
        g.points.push_back(f.points[k]);
        g.uv.push_back(f.uv[k]);
      }
      if (!EstimateFramePose(cam.model, opt_.min_corners_per_frame, &g)) {
        ++cs.rejected;
        continue;
      }
      sum_sq += g.sum_sq_px;
      dof += 2 * static_cast<long>(g.points.size()) - 6;
      cs.corners += static_cast<int>(g.points.size());
      kept.push_back(std::move(g));
    }
    cs.frames = std::move(kept);
    if (cs.frames.size() < 10) {
      throw std::runtime_error("camera " + cam.name + ": only " + std::to_string(cs.frames.size()) +
                               " frames with a target pose (expected at least 10)");
    }
    // Pixel noise with the intrinsics held fixed: the frames' own residual variance.
    cs.pixel_sigma_px = std::sqrt(sum_sq / std::max<long>(dof, 1));
  }
}

template <int N>
void Solver<N>::InitialiseTimeAndRotation() {
  const GyroIntegral gyro_int(imu_t_, in_.gyro);
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cs = cams_[c];
    std::vector<double> periods;
    for (size_t i = 1; i < cs.frames.size(); ++i)
      periods.push_back(cs.frames[i].t_cam - cs.frames[i - 1].t_cam);
    const double period = Median(periods);
    std::vector<double> mid, dt, norm;
    std::vector<Eigen::Vector3d> w_cam;
    for (size_t i = 1; i < cs.frames.size(); ++i) {
      const double d = cs.frames[i].t_cam - cs.frames[i - 1].t_cam;
      if (d > 1.5 * period) continue;  // a gap: the rate over it is not a rate at one time
      // Camera-frame rate: Log(R_CT_i R_CT_{i+1}^T) / dt
      const Eigen::Vector3d w = so3::Log<double>(cs.frames[i - 1].cam_from_target.rotation *
                                                 cs.frames[i].cam_from_target.rotation.conjugate()) /
                                d;
      mid.push_back(0.5 * (cs.frames[i].t_cam + cs.frames[i - 1].t_cam));
      dt.push_back(d);
      norm.push_back(w.norm());
      w_cam.push_back(w);
    }
    if (mid.size() < 10)
      throw std::runtime_error("camera " + in_.cameras[c].name + ": too few consecutive frames");
    if (opt_.estimate_time_offset) {
      cs.offset = EstimateTimeOffsetByCorrelation(imu_t_, in_.gyro, mid, dt, norm, opt_.max_time_offset_s,
                                                  &cs.correlation);
    }
    cs.offset_initial = cs.offset;
    if (!opt_.held.time_offset_s.empty()) cs.offset = opt_.held.time_offset_s[c];
    // mean gyro = R_BC w_cam + b_g: alternate Kabsch for R_BC and the mean for b_g.
    std::vector<Eigen::Vector3d> a, b;
    for (size_t k = 0; k < mid.size(); ++k) {
      Eigen::Vector3d g;
      if (!gyro_int.Mean(mid[k] - 0.5 * dt[k] + cs.offset, mid[k] + 0.5 * dt[k] + cs.offset, &g)) continue;
      a.push_back(w_cam[k]);
      b.push_back(g);
    }
    if (a.size() < 10)
      throw std::runtime_error("camera " + in_.cameras[c].name + ": too few frames overlap the IMU");
    Eigen::Vector3d bias = Eigen::Vector3d::Zero();
    Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
    for (int it = 0; it < 5; ++it) {
      std::vector<Eigen::Vector3d> bb(b.size());
      for (size_t k = 0; k < b.size(); ++k) bb[k] = b[k] - bias;
      R = FitRotation(a, bb);
      bias.setZero();
      for (size_t k = 0; k < b.size(); ++k) bias += b[k] - R * a[k];
      bias /= static_cast<double>(b.size());
    }
    cs.q_bc_init = Eigen::Quaterniond(R);
    if (c == 0) gyro_bias_init_ = bias;
  }
  // The reference camera's rotation from the rates; translation zero (a lever arm of a few cm
  // is recovered by the solve). Other cameras start from the chain.
  // Held T_BS start (and stay) where given: the reference camera's is body_from_ref.
  const auto& held = opt_.held.body_from_sensor;
  const Rigid3d body_from_ref = held.empty() ? Rigid3d(cams_[0].q_bc_init, Eigen::Vector3d::Zero()) : held[0];
  for (size_t c = 0; c < cams_.size(); ++c) {
    const Rigid3d body_from_cam =
        held.empty() ? body_from_ref * in_.cameras[c].cam_from_ref.Inverse() : held[c];
    const Rigid3d block = c == 0 || !opt_.refine_camera_chain ? body_from_ref : body_from_cam;
    const Eigen::Quaterniond q = block.rotation;
    cams_[c].q[0] = q.x();
    cams_[c].q[1] = q.y();
    cams_[c].q[2] = q.z();
    cams_[c].q[3] = q.w();
    for (int i = 0; i < 3; ++i) cams_[c].t[i] = block.translation[i];
  }
}

template <int N>
void Solver<N>::InitialiseSpline() {
  // Body poses seen by every camera, at body time t_cam + offset.
  struct Sample {
    double t;
    Rigid3d world_from_body;
  };
  const double dt = opt_.knot_spacing_s;
  // A frame must stay inside the spline, with room for its segment margin, while the offset is
  // refined: keep (margin + 1) knot spacings plus 10 ms between it and the IMU span's ends.
  const double margin = (kSegmentMargin + 2) * dt + 0.01;
  const double a = imu_t_.front(), b = imu_t_.back();
  std::vector<Sample> samples;
  double tmin = 1e300, tmax = -1e300;
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cs = cams_[c];
    const Rigid3d cam_from_body = BodyFromCam(c).Inverse();
    std::vector<FrameObs> kept;
    for (auto& f : cs.frames) {
      const double tb = f.t_cam + cs.offset;
      if (tb < a + margin || tb > b - margin) {
        ++cs.rejected;  // outside the IMU span
        cs.corners -= static_cast<int>(f.points.size());
        continue;
      }
      samples.push_back({tb, f.cam_from_target.Inverse() * cam_from_body});
      tmin = std::min(tmin, tb);
      tmax = std::max(tmax, tb);
      kept.push_back(std::move(f));
    }
    cs.frames = std::move(kept);
    if (cs.frames.size() < 10) {
      throw std::runtime_error("camera " + in_.cameras[c].name +
                               ": fewer than 10 frames inside the IMU span after "
                               "the time offset of " +
                               std::to_string(cs.offset) + " s");
    }
  }
  std::sort(samples.begin(), samples.end(), [](const Sample& x, const Sample& y) { return x.t < y.t; });
  const double start = std::max(a, tmin - margin), end = std::min(b, tmax + margin);
  grid_.t0 = start;
  grid_.dt = dt;
  // floor: every segment, up to the last, then holds IMU samples (a knot touched by nothing has
  // no information and makes the covariance singular); the frames keep `margin` from the end.
  grid_.num_knots = static_cast<int>(std::floor((end - start) / dt)) + N - 1;
  bias_grid_.t0 = start;
  bias_grid_.dt = opt_.bias_knot_spacing_s;
  bias_grid_.num_knots = static_cast<int>(std::ceil((end - start) / bias_grid_.dt)) + kBiasOrder - 1;
  result_.spline_start_s = start;
  result_.spline_end_s = grid_.MaxTime(N);
  result_.num_pose_knots = grid_.num_knots;
  result_.num_bias_knots = bias_grid_.num_knots;

  // Knot j weighs most around t0 + (j + 1 - N/2) dt (the middle of its support): start it at
  // the pose interpolated there.
  rot_.resize(grid_.num_knots);
  pos_.resize(grid_.num_knots);
  size_t s = 0;
  Eigen::Quaterniond q_prev = samples.front().world_from_body.rotation;
  for (int j = 0; j < grid_.num_knots; ++j) {
    const double t = std::clamp(grid_.t0 + (j + 1 - 0.5 * N) * dt, samples.front().t, samples.back().t);
    while (s + 2 < samples.size() && samples[s + 1].t < t) ++s;
    const Sample& s0 = samples[s];
    const Sample& s1 = samples[std::min(s + 1, samples.size() - 1)];
    const double w = s1.t > s0.t ? std::clamp((t - s0.t) / (s1.t - s0.t), 0.0, 1.0) : 0.0;
    Eigen::Quaterniond q = s0.world_from_body.rotation.slerp(w, s1.world_from_body.rotation);
    if (q.dot(q_prev) < 0) q.coeffs() *= -1.0;
    q_prev = q;
    const Eigen::Vector3d p = (1 - w) * s0.world_from_body.translation + w * s1.world_from_body.translation;
    rot_[j] = {q.x(), q.y(), q.z(), q.w()};
    pos_[j] = {p.x(), p.y(), p.z()};
  }
  bg_.assign(bias_grid_.num_knots, {gyro_bias_init_.x(), gyro_bias_init_.y(), gyro_bias_init_.z()});
  ba_.assign(bias_grid_.num_knots, {0.0, 0.0, 0.0});

  imu_first_ = static_cast<int>(std::lower_bound(imu_t_.begin(), imu_t_.end(), start) - imu_t_.begin());
  imu_last_ =
      static_cast<int>(std::upper_bound(imu_t_.begin(), imu_t_.end(), grid_.MaxTime(N)) - imu_t_.begin()) - 1;
  // Gravity: over a sequence that starts and ends near rest, the mean of R_WB f_B is -g_W.
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  const spline::So3Spline<N> rs(grid_.t0, dt, [&] {
    std::vector<Eigen::Quaterniond> k;
    for (const auto& r : rot_) k.push_back(QuatFromXyzw(r.data()));
    return k;
  }());
  for (int i = imu_first_; i <= imu_last_; ++i) sum += rs.Rotation(imu_t_[i]) * in_.accel.row(i).transpose();
  const Eigen::Quaterniond g = GravityBlockFromDirection(-sum);
  gravity_[0] = g.x(), gravity_[1] = g.y(), gravity_[2] = g.z(), gravity_[3] = g.w();
}

template <int N>
FrameGeometry<N> Solver<N>::Geometry(size_t c, const FrameObs& f) const {
  FrameGeometry<N> g;
  g.grid = grid_;
  g.t_cam = f.t_cam;
  g.ref_from_cam = RefFromCam(c);
  int seg;
  double u;
  if (!grid_.Locate(f.t_cam + cams_[c].offset, N, &seg, &u)) {
    throw std::runtime_error("camera " + in_.cameras[c].name + ": time offset " +
                             std::to_string(cams_[c].offset) +
                             " s moved a frame off the spline (expected |offset - initial| < spline margin)");
  }
  g.first_knot = std::clamp(seg - kSegmentMargin, 0, grid_.num_knots - kKnots);
  return g;
}

template <int N>
void Solver<N>::FrameBlocks(size_t c, const FrameGeometry<N>& g, std::vector<double*>* blocks) {
  blocks->clear();
  for (int j = 0; j < kKnots; ++j) blocks->push_back(rot_[g.first_knot + j].data());
  for (int j = 0; j < kKnots; ++j) blocks->push_back(pos_[g.first_knot + j].data());
  blocks->push_back(QBlock(c));
  blocks->push_back(TBlock(c));
  blocks->push_back(&cams_[c].offset);
}

template <int N>
ProblemLayout Solver<N>::BuildProblem(ceres::Problem* problem, const ProblemSpec& spec) {
  ProblemLayout layout;
  AddParameterBlocks(problem, spec, &layout);
  AddImuResiduals(problem, spec.imu_matrices, &layout);
  AddBiasPrior(problem, &layout);
  for (size_t c = 0; c < cams_.size(); ++c) {
    const long before = layout.num_rows;
    layout.cameras.push_back(AddFrameResiduals(problem, c, &layout.num_rows));
    long row = before;
    for (const auto& f : cams_[c].frames) {
      const long rows = opt_.exact_reprojection ? 2 * static_cast<long>(f.points.size()) : 6;
      layout.row_time.insert(layout.row_time.end(), rows, f.t_cam + cams_[c].offset);
      row += rows;
    }
    if (row != layout.num_rows) throw std::logic_error("CalibrateCameraImu: frame rows mismatch");
  }
  return layout;
}

template <int N>
bool Solver<N>::GravityMagnitudeEstimated() const {
  // What the accelerometer determines of |g|. It measures f_B = M_a R_WB^T (a_W - g_W) + b_a with
  // a_W = d^2p_WB/dt^2 metric (the camera poses fix the scale through the target's size), and
  // g_W = |g| R_WG (0, 0, -1): the static part is |g| M_a R^T R_WG (0,0,-1), the dynamic part
  // M_a R^T a_W.
  // - Calibrated (M_a = I): |g| is the length of the static part and is determined on its own,
  //   as well as the direction is (std of order sigma_a / sqrt(n), the bias spline taking the
  //   slow part).
  // - Scale-misalignment: a common scale k of M_a (M_a = k M') enters the static part only as
  //   the product k |g|, so the static part (gravity seen in many orientations, the bulk of the
  //   accelerometer's information) fixes k |g| and M' but not the split; only the dynamic part
  //   k M' R^T a_W (|a_W| ~ 1 m/s^2 against |g| ~ 10) separates them, with a std of |g| about
  //   |g| / a_rms times that of k from the dynamic part alone. Held instead, an error e in |g|
  //   is not taken up by k alone: the static part sees gravity along the few body directions
  //   the motion turns it through, so the axes' scales, the misalignments, M_g and the
  //   camera-IMU rotation share it (a 0.27 % error moved the rotation and M_g by about one std
  //   in simulation, camera_imu_gravity_test.cc). So |g| is estimated here too: the weak
  //   separation shows as its larger std and the M_a scales' correlation with it, and a wrong
  //   --gravity moves nothing.
  // Held only when asked (estimate_gravity_magnitude false) and in the target-scale solve (a
  // target of the wrong size, untrusted anyway, whose scale s multiplies a_W like k does).
  return opt_.estimate_gravity_magnitude && !estimate_target_scale_;
}

template <int N>
void Solver<N>::AddParameterBlocks(ceres::Problem* problem, const ProblemSpec& spec, ProblemLayout* layout) {
  // One manifold object per kind, shared by the blocks (the problem deletes it once).
  ceres::Manifold* rotation = NewRotationManifold();
  for (auto& r : rot_)
    problem->AddParameterBlock(r.data(), 4, rotation), layout->nuisance.push_back(r.data());
  for (auto& p : pos_) problem->AddParameterBlock(p.data(), 3), layout->nuisance.push_back(p.data());
  for (auto* biases : {&bg_, &ba_}) {
    for (auto& v : *biases) problem->AddParameterBlock(v.data(), 3), layout->nuisance.push_back(v.data());
  }
  problem->AddParameterBlock(gravity_, 4, NewGravityManifold());
  problem->AddParameterBlock(gravity_magnitude_, 1);
  if (!spec.refine_extrinsics || !GravityMagnitudeEstimated())
    problem->SetParameterBlockConstant(gravity_magnitude_);
  // Interest blocks in the covariance's order: T_BS blocks, offsets, gravity, |g|, IMU matrices.
  const size_t num_ext = opt_.refine_camera_chain ? cams_.size() : 1;
  for (size_t c = 0; c < num_ext; ++c) {
    problem->AddParameterBlock(cams_[c].q, 4, rotation);
    problem->AddParameterBlock(cams_[c].t, 3);
    layout->interest.push_back(cams_[c].q);
    layout->interest.push_back(cams_[c].t);
    if (!spec.refine_extrinsics || (spec.hold_given && !opt_.held.body_from_sensor.empty())) {
      problem->SetParameterBlockConstant(cams_[c].q);
      problem->SetParameterBlockConstant(cams_[c].t);
    }
  }
  for (auto& cs : cams_) {
    problem->AddParameterBlock(&cs.offset, 1);
    if (!opt_.estimate_time_offset || !spec.refine_extrinsics ||
        (spec.hold_given && !opt_.held.time_offset_s.empty())) {
      problem->SetParameterBlockConstant(&cs.offset);
    }
    if (opt_.estimate_time_offset) layout->interest.push_back(&cs.offset);
  }
  layout->interest.push_back(gravity_);
  layout->interest.push_back(gravity_magnitude_);
  if (spec.imu_matrices) {
    for (double* m : {mg_.data(), ma_.data()}) {
      problem->AddParameterBlock(m, imu::NumMatrixParams(m == mg_.data() ? kShapes.gyro : kShapes.accel));
      if (!spec.refine_extrinsics || !spec.imu_matrices_free || (spec.hold_given && opt_.held.imu_matrices)) {
        problem->SetParameterBlockConstant(m);
      }
      layout->interest.push_back(m);
    }
    problem->AddParameterBlock(target_scale_, 1);
    if (!spec.target_scale_free) problem->SetParameterBlockConstant(target_scale_);
    layout->interest.push_back(target_scale_);
  }
}

template <int N>
void Solver<N>::AddImuResiduals(ceres::Problem* problem, bool imu_matrices, ProblemLayout* layout) {
  // One 6-row block per sample: gyro rows [0, 3), accel rows [3, 6).
  layout->gyro = {layout->num_rows, 0, 6, 3};
  layout->accel = {layout->num_rows + 3, 0, 6, 3};
  for (int i = imu_first_; i <= imu_last_; ++i) {
    int seg, bseg;
    double u, ub;
    if (!grid_.Locate(imu_t_[i], N, &seg, &u) || !bias_grid_.Locate(imu_t_[i], kBiasOrder, &bseg, &ub))
      continue;
    auto* f = new ImuFunctor<N>{u,
                                1.0 / grid_.dt,
                                ub,
                                1.0 / bias_grid_.dt,
                                in_.gyro.row(i).transpose(),
                                in_.accel.row(i).transpose(),
                                1.0 / sigma_g_,
                                1.0 / sigma_a_,
                                imu_matrices};
    auto* cost = new ceres::DynamicAutoDiffCostFunction<ImuFunctor<N>, kStride>(f);
    std::vector<double*> blocks;
    for (int j = 0; j < N; ++j) blocks.push_back(rot_[seg + j].data()), cost->AddParameterBlock(4);
    for (int j = 0; j < N; ++j) blocks.push_back(pos_[seg + j].data()), cost->AddParameterBlock(3);
    for (int j = 0; j < kBiasOrder; ++j) blocks.push_back(bg_[bseg + j].data()), cost->AddParameterBlock(3);
    for (int j = 0; j < kBiasOrder; ++j) blocks.push_back(ba_[bseg + j].data()), cost->AddParameterBlock(3);
    blocks.push_back(gravity_), cost->AddParameterBlock(4);
    blocks.push_back(gravity_magnitude_), cost->AddParameterBlock(1);
    if (imu_matrices) {
      blocks.push_back(mg_.data()), cost->AddParameterBlock(imu::NumMatrixParams(kShapes.gyro));
      blocks.push_back(ma_.data()), cost->AddParameterBlock(imu::NumMatrixParams(kShapes.accel));
      blocks.push_back(target_scale_), cost->AddParameterBlock(1);
    }
    cost->SetNumResiduals(6);
    problem->AddResidualBlock(cost, nullptr, blocks);
    layout->row_time.insert(layout->row_time.end(), 6, imu_t_[i]);
    ++layout->gyro.count;
    ++layout->accel.count;
    layout->num_rows += 6;
  }
}

template <int N>
void Solver<N>::AddBiasPrior(ceres::Problem* problem, ProblemLayout* layout) {
  // Bias random walk between knots: over a spacing dtb the bias moves by rw * sqrt(dtb).
  const imu::DiscreteImuNoise step = imu::Discretise(in_.noise, bias_grid_.dt);
  const long first = layout->num_rows;
  for (size_t j = 0; j + 1 < bg_.size(); ++j) {
    problem->AddResidualBlock(new ceres::AutoDiffCostFunction<BiasWalkFunctor, 3, 3, 3>(
                                  new BiasWalkFunctor{1.0 / step.gyro_bias_step_sigma}),
                              nullptr, bg_[j].data(), bg_[j + 1].data());
    problem->AddResidualBlock(new ceres::AutoDiffCostFunction<BiasWalkFunctor, 3, 3, 3>(
                                  new BiasWalkFunctor{1.0 / step.accel_bias_step_sigma}),
                              nullptr, ba_[j].data(), ba_[j + 1].data());
    layout->num_rows += 6;
    // Between the two knots' centres t0 + (j + 1 - K/2) dt and the next.
    layout->row_time.insert(
        layout->row_time.end(), 6,
        bias_grid_.t0 + (static_cast<double>(j) + 1.5 - 0.5 * kBiasOrder) * bias_grid_.dt);
  }
  layout->bias_prior = ResidualRows::Range(first, layout->num_rows);
}

template <int N>
ResidualRows Solver<N>::AddFrameResiduals(ceres::Problem* problem, size_t c, long* num_rows) {
  const long first = *num_rows;
  auto& cs = cams_[c];
  std::vector<double*> blocks;
  for (const auto& f : cs.frames) {
    const FrameGeometry<N> g = Geometry(c, f);
    FrameBlocks(c, g, &blocks);
    ceres::DynamicCostFunction* cost;
    if (opt_.exact_reprojection) {
      auto* fn = new FrameCornersFunctor<N>();
      static_cast<FrameGeometry<N>&>(*fn) = g;
      fn->model = in_.cameras[c].model;
      fn->points = &f.points;
      fn->uv = &f.uv;
      fn->inv_sigma = 1.0 / cs.pixel_sigma_px;
      auto* dc = new ceres::DynamicAutoDiffCostFunction<FrameCornersFunctor<N>, kStride>(fn);
      dc->SetNumResiduals(2 * static_cast<int>(f.points.size()));
      cost = dc;
    } else {
      auto* fn = new FramePoseFunctor<N>();
      static_cast<FrameGeometry<N>&>(*fn) = g;
      fn->q_hat = f.cam_from_target.rotation;
      fn->t_hat = f.cam_from_target.translation;
      const Eigen::Matrix<double, 6, 6> H = f.information / (cs.pixel_sigma_px * cs.pixel_sigma_px);
      Eigen::LLT<Eigen::Matrix<double, 6, 6>> llt(H);
      fn->Lt = llt.matrixU();  // H = U^T U, so L^T = U
      auto* dc = new ceres::DynamicAutoDiffCostFunction<FramePoseFunctor<N>, kStride>(fn);
      dc->SetNumResiduals(6);
      cost = dc;
    }
    for (int j = 0; j < 2 * kKnots; ++j) cost->AddParameterBlock(j < kKnots ? 4 : 3);
    cost->AddParameterBlock(4);
    cost->AddParameterBlock(3);
    cost->AddParameterBlock(1);
    problem->AddResidualBlock(cost, nullptr, blocks);
    *num_rows += cost->num_residuals();
  }
  return ResidualRows::Range(first, *num_rows);
}

template <int N>
ceres::Solver::Summary Solver<N>::Solve(bool refine_extrinsics) {
  ceres::Solver::Summary summary;
  // The problem is rebuilt around the current offsets: a frame can only move by the segment
  // margin within one solve, so a solve that moved an offset by more than half a knot spacing
  // is repeated (offsets far from the initial guess converge over a few rounds).
  for (int round = 0; round < 4; ++round) {
    std::vector<double> before;
    for (const auto& cs : cams_) before.push_back(cs.offset);
    ceres::Problem problem;
    ProblemSpec spec;
    spec.refine_extrinsics = refine_extrinsics;
    spec.imu_matrices = model_ == ImuModel::kScaleMisalignment || estimate_target_scale_;
    spec.imu_matrices_free = model_ == ImuModel::kScaleMisalignment;
    spec.target_scale_free = estimate_target_scale_;
    BuildProblem(&problem, spec);
    ceres::Solver::Options o;
    o.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    o.max_num_iterations = opt_.max_iterations;
    o.num_threads = opt_.num_threads;
    o.function_tolerance = 1e-10;
    o.gradient_tolerance = 1e-12;
    o.parameter_tolerance = 1e-10;
    o.logging_type = ceres::SILENT;
    summary = SolveWithHooks(o, &problem, hooks_, &timer_.current());
    result_.num_iterations += static_cast<int>(summary.iterations.size());
    if (!refine_extrinsics) break;
    double moved = 0.0;
    for (size_t c = 0; c < cams_.size(); ++c) moved = std::max(moved, std::abs(cams_[c].offset - before[c]));
    if (moved < 0.5 * grid_.dt) break;
  }
  result_.final_cost = summary.final_cost;
  return summary;
}

template <int N>
void Solver<N>::Covariance() {
  // The covariance problem always carries the IMU matrices: the scale-misalignment model
  // estimates them; the calibrated model has them at identity for its score test, and its
  // covariance is then the one with them held there.
  // The target scale is always held at 1 (scored only).
  ceres::Problem problem;
  ProblemSpec spec;
  spec.imu_matrices = true;
  spec.target_scale_free = true;
  spec.hold_given = false;
  const ProblemLayout layout = BuildProblem(&problem, spec);
  const MarginalInformation info = Marginalise(&problem, layout);
  ResidualCorrelation(info, layout);
  std::vector<double*> kept = layout.interest;
  const bool calibrated = model_ == ImuModel::kCalibrated;
  kept.erase(std::remove_if(kept.begin(), kept.end(),
                            [&](double* p) {
                              return p == target_scale_ ||
                                     (calibrated && (p == mg_.data() || p == ma_.data())) ||
                                     (p == gravity_magnitude_ && !GravityMagnitudeEstimated());
                            }),
             kept.end());
  TargetScaleTest(info, kept);
  if (calibrated) ImuModelTest(info, kept);
  std::map<const double*, int> column;
  const Eigen::MatrixXd cov_white = InvertInformation(info, kept, &column);
  StoreCovariance(cov_white, column);
  if (!opt_.held.empty() && opt_.held.steps) HeldSteps(&problem, layout, kept);
  for (auto& cr : result_.cameras) {
    cr.body_from_sensor_covariance_white = cr.body_from_sensor_covariance;
    cr.rotation_std_white = cr.rotation_std;
    cr.translation_std_white = cr.translation_std;
    cr.rotation_std_total_white = cr.rotation_std_total;
    cr.translation_std_total_white = cr.translation_std_total;
    cr.time_offset_std_white_s = cr.time_offset_std_s;
  }
  result_.gravity_direction_std_white = result_.gravity_direction_std;
  result_.gravity_magnitude_std_white = result_.gravity_magnitude_std;
  result_.gyro_matrix_std_white = result_.gyro_matrix_std;
  result_.accel_matrix_std_white = result_.accel_matrix_std;
  // The stated covariance: the sandwich over the kept blocks (the others held at their values,
  // so their rows and columns of S and M are simply dropped).
  std::vector<int> cols;
  for (double* b : kept) {
    const std::vector<int> own = info.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  StoreCovariance(SandwichCovariance(info.S(cols, cols), info.M(cols, cols)), column);
}

template <int N>
void Solver<N>::HeldSteps(ceres::Problem* problem, const ProblemLayout& layout,
                          const std::vector<double*>& kept) {
  // The step of the solver's own (unweighted) problem: the trajectory, biases and estimated
  // quantities are at its optimum, so their gradient vanishes and the held columns' gradient
  // alone moves them. With the variance scales' weights instead, a held value far off (whose
  // sensor they down-weight) leaves a gradient on the trajectory that the interest columns
  // without it would misattribute to the other sensors' held values.
  const MarginalInformation u =
      solvers::Marginalise(problem, layout.nuisance, layout.interest, opt_.num_threads);
  std::vector<int> cols;
  std::map<const double*, int> column;
  for (double* b : kept) {
    column[b] = static_cast<int>(cols.size());
    const std::vector<int> own = u.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  Eigen::VectorXd g = u.gradient(cols);
  std::vector<bool> held(g.size(), false);
  auto mark = [&](const double* b, int size) {
    for (int k = 0; k < size; ++k) held[column.at(b) + k] = true;
  };
  const size_t num_ext = opt_.refine_camera_chain ? cams_.size() : 1;
  for (size_t c = 0; c < num_ext && !opt_.held.body_from_sensor.empty(); ++c)
    mark(cams_[c].q, 3), mark(cams_[c].t, 3);
  for (size_t c = 0; c < cams_.size() && !opt_.held.time_offset_s.empty(); ++c) mark(&cams_[c].offset, 1);
  if (opt_.held.imu_matrices && column.count(mg_.data())) {
    mark(mg_.data(), imu::NumMatrixParams(kShapes.gyro));
    mark(ma_.data(), imu::NumMatrixParams(kShapes.accel));
  }
  for (Eigen::Index k = 0; k < g.size(); ++k)
    if (!held[k]) g[k] = 0.0;
  const Eigen::VectorXd delta = -(InverseInformation(u.S(cols, cols)) * g);
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cr = result_.cameras[c];
    if (!opt_.held.body_from_sensor.empty()) {
      // The block's tangent mapped to body_from_cam as in StoreCovariance.
      Eigen::Matrix<double, 6, 6> Jm = Eigen::Matrix<double, 6, 6>::Identity();
      Jm.block<3, 3>(3, 0) = -so3::Hat<double>(QuatFromXyzw(QBlock(c)) * RefFromCam(c).translation);
      Eigen::Matrix<double, 6, 1> d;
      d << delta.segment<3>(column.at(QBlock(c))), delta.segment<3>(column.at(TBlock(c)));
      cr.held_step = Jm * d;
    }
    if (!opt_.held.time_offset_s.empty()) cr.held_time_offset_step_s = delta[column.at(&cams_[c].offset)];
  }
}

template <int N>
void Solver<N>::ResidualCorrelation(const MarginalInformation& m, const ProblemLayout& layout) {
  // Each stream's residuals (whitened by the stated noise) in time order, and the inflation of
  // the variance of their sum by their autocorrelation over the covariance's bandwidth.
  result_.covariance_bandwidth_s = m.bandwidth_s;
  const Eigen::VectorXd& r = m.residuals;
  auto stream = [&](const ResidualRows& rows) {
    Eigen::MatrixXd x(rows.count, rows.width);
    for (long k = 0; k < rows.count; ++k)
      x.row(k) = r.segment(rows.first + k * rows.stride, rows.width).transpose();
    return x;
  };
  const int imu_lags = static_cast<int>(std::lround(m.bandwidth_s / imu_dt_));
  result_.gyro_residual_autocorrelation = IntegratedAutocorrelation(stream(layout.gyro), imu_lags);
  result_.accel_residual_autocorrelation = IntegratedAutocorrelation(stream(layout.accel), imu_lags);
  if (opt_.exact_reprojection) return;  // per-corner rows: no fixed width per frame
  for (size_t c = 0; c < cams_.size(); ++c) {
    const auto& frames = cams_[c].frames;
    const ResidualRows& rows = layout.cameras[c];
    if (frames.size() < 2) continue;
    const double period = (frames.back().t_cam - frames.front().t_cam) / (frames.size() - 1);
    const int lags = period > 0 ? static_cast<int>(std::lround(m.bandwidth_s / period)) : 0;
    result_.cameras[c].residual_autocorrelation =
        IntegratedAutocorrelation(stream({rows.first, static_cast<long>(frames.size()), 6, 6}), lags);
  }
}

template <int N>
MarginalInformation Solver<N>::Marginalise(ceres::Problem* problem, const ProblemLayout& layout) {
  // Time bins of one IMU period; the bandwidth at least four times a pose knot's support
  // (N knot spacings), see ScoreTimes.
  ScoreTimes times;
  times.row_time_s = layout.row_time;
  times.bin_s = imu_dt_;
  times.min_bandwidth_s = 4.0 * N * grid_.dt;
  // Streams: gyro 0, accel 1, camera c 2 + c; the bias prior none.
  times.row_stream.assign(layout.num_rows, -1);
  for (long k = 0; k < layout.gyro.count; ++k) {
    for (long j = 0; j < 3; ++j) {
      times.row_stream[layout.gyro.first + k * layout.gyro.stride + j] = 0;
      times.row_stream[layout.accel.first + k * layout.accel.stride + j] = 1;
    }
  }
  for (size_t c = 0; c < layout.cameras.size(); ++c) {
    const ResidualRows& rows = layout.cameras[c];
    for (long k = rows.first; k < rows.first + rows.size(); ++k)
      times.row_stream[k] = 2 + static_cast<int>(c);
  }
  MarginalInformation m = solvers::Marginalise(
      problem, layout.nuisance, layout.interest, opt_.num_threads,
      [&](const Eigen::VectorXd& r) {
        if (r.size() != layout.num_rows) {
          throw std::logic_error("CalibrateCameraImu: residual layout mismatch");
        }
        return VarianceScales(layout, r);
      },
      &times);
  if (!m.nuisance_determined)
    result_.trust.Fail("the trajectory and biases are not determined (singular information matrix)");
  return m;
}

template <int N>
Eigen::VectorXd Solver<N>::VarianceScales(const ProblemLayout& layout, const Eigen::VectorXd& r) {
  // Variance components. Each sensor's residuals are whitened by its stated noise; when its chi^2
  // per residual exceeds 1 the stated noise is optimistic for this data (noise or unmodelled
  // motion the spline cannot follow), and that sensor's information is divided by the excess,
  // s_k = max(1, chi^2_k / n_k), rather than inflating every sensor by the pooled chi^2 / dof
  // (which would let the many well-modelled residuals of one sensor hide another's misfit).
  // A camera's excess is measured on its pose residuals: the spline pose against each frame's own
  // best pose, 6 per frame. The compressed form is exactly that; the exact form's chi^2 also
  // holds each frame's own residual sum at its best pose, which is subtracted, so both forms get
  // the same scale. The bias random-walk prior is not rescaled. Returns the row weights
  // 1 / sqrt(s_k).
  Eigen::VectorXd weight = Eigen::VectorXd::Ones(layout.num_rows);
  auto scale = [&](const ResidualRows& rows, double chi2, double n) {
    const double s = std::max(1.0, chi2 / std::max(1.0, n));
    rows.Fill(1.0 / std::sqrt(s), &weight);
    return s;
  };
  result_.gyro_variance_scale = scale(layout.gyro, layout.gyro.SquaredNorm(r), layout.gyro.size());
  result_.accel_variance_scale = scale(layout.accel, layout.accel.SquaredNorm(r), layout.accel.size());
  for (size_t c = 0; c < cams_.size(); ++c) {
    const CameraState& cs = cams_[c];
    double chi2 = layout.cameras[c].SquaredNorm(r);
    if (opt_.exact_reprojection) {
      for (const auto& f : cs.frames) chi2 -= f.sum_sq_px / (cs.pixel_sigma_px * cs.pixel_sigma_px);
    }
    result_.cameras[c].variance_scale = scale(layout.cameras[c], chi2, 6.0 * cs.frames.size());
  }
  return weight;
}

template <int N>
typename Solver<N>::Score Solver<N>::ScoreOf(const MarginalInformation& m, const std::vector<double*>& tested,
                                             const std::vector<double*>& others) const {
  std::vector<int> ct, co;
  for (double* b : tested)
    for (int k : m.Columns(b)) ct.push_back(k);
  for (double* b : others)
    for (int k : m.Columns(b)) co.push_back(k);
  const Eigen::MatrixXd Soo = m.S(co, co), Sto = m.S(ct, co);
  // An undetermined direction of the others drops out of their pseudo-inverse.
  const Eigen::MatrixXd Soo_pinv = InverseInformation(Soo);
  Score s;
  s.information = m.S(ct, ct) - Sto * Soo_pinv * Sto.transpose();
  s.information = 0.5 * (s.information + s.information.transpose());
  // The tested gradient alone: the others' (and the trajectory's) gradients vanish at the
  // solution of the unweighted problem; after the variance scales reweight the sensors they do
  // not quite, and correcting for the others but not the trajectory would be inconsistent.
  const Eigen::VectorXd g = m.gradient(ct);
  const Eigen::VectorXd x = s.information.ldlt().solve(g);
  s.statistic_white = g.dot(x);
  s.step = -x;
  // The tested efficient score per time bin is G_t - S_to S_oo^+ G_o: its variance is
  // V = B M B^T with B = [I, -S_to S_oo^+] over the columns [tested, others], M estimated from
  // the scores at the one-step unrestricted fit (marginal.h: at the restricted fit the misfit of
  // a true alternative inflates M and takes the test's power): the step d_t = -C^-1 g on the
  // tested columns, d_o = -S_oo^+ S_ot d_t on the others, zero on blocks in neither.
  std::vector<int> cto = ct;
  cto.insert(cto.end(), co.begin(), co.end());
  Eigen::MatrixXd B(ct.size(), cto.size());
  B << Eigen::MatrixXd::Identity(ct.size(), ct.size()), -Sto * Soo_pinv;
  Eigen::VectorXd d = Eigen::VectorXd::Zero(m.S.rows());
  d(ct) = s.step;
  d(co) = -Soo_pinv * Sto.transpose() * s.step;
  s.variance = B * m.MiddleTermAt(d)(cto, cto) * B.transpose();
  // Never below the information C, g's variance if the residuals were white (AtLeast, marginal.h):
  // the robust statistic is then at most the white one.
  s.variance = AtLeast(0.5 * (s.variance + s.variance.transpose()), s.information);
  s.statistic = g.dot(InverseInformation(s.variance) * g);
  return s;
}

namespace {
std::string PValueText(double p) {
  char t[32];
  if (p > 1e-16) {
    std::snprintf(t, sizeof t, "= %.1e", p);
  } else {
    std::snprintf(t, sizeof t, "< 1e-16");
  }
  return t;
}
}  // namespace

template <int N>
void Solver<N>::ImuModelTest(const MarginalInformation& m, const std::vector<double*>& estimated) {
  // Score (Lagrange multiplier) test of the calibrated model against scale-misalignment, at no
  // extra solve: with g the gradient J^T r of the (weighted) cost in the IMU-matrix directions
  // at M = I, LM = g^T V^-1 g is chi^2 with 15 dof when the IMU is calibrated, V the variance of
  // g: the Newey-West estimate of the efficient score's variance (ScoreOf), so that residuals
  // correlated in time (which make g larger than C, their information with the estimated
  // quantities eliminated, predicts) are not read as an IMU error; g^T C^-1 g is kept beside
  // it. It holds only where the data determine every tested term: a direction of C with little information
  // (rotation about one axis leaves the other axes' gyro terms free) turns trajectory misfit into an apparent
  // IMU error, so the test is skipped when the worst-determined combination's std 1 / sqrt(min eig C) exceeds
  // imu_model_check_max_std.
  const Score s = ScoreOf(m, {mg_.data(), ma_.data()}, estimated);
  result_.imu_model_score = s.statistic;
  result_.imu_model_score_white = s.statistic_white;
  result_.imu_model_score_dof = static_cast<int>(s.step.size());
  const double min_ev =
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(s.information).eigenvalues().minCoeff();
  result_.imu_model_check_max_std =
      min_ev > 0 ? 1.0 / std::sqrt(min_ev) : std::numeric_limits<double>::infinity();
  char msg[400];
  if (!(result_.imu_model_check_max_std <= opt_.imu_model_check_max_std)) {
    result_.imu_model_check_skipped = true;
    result_.imu_model_score_p_value = 1.0;
    result_.imu_model_misspecified = false;
    std::snprintf(
        msg, sizeof msg,
        "IMU model not tested: the motion does not excite the scale/misalignment terms (their weakest "
        "combination has std %.3g > %.3g; rotate and accelerate about every axis)",
        result_.imu_model_check_max_std, opt_.imu_model_check_max_std);
    result_.imu_model_check = msg;
    return;
  }
  // P(chi^2_k > x) = Q(k/2, x/2), the regularised upper incomplete gamma function.
  const double dof = result_.imu_model_score_dof, stat = result_.imu_model_score;
  result_.imu_model_score_p_value = imu::ChiSquareUpperTail(stat, static_cast<int>(dof));
  result_.imu_model_misspecified = result_.imu_model_score_p_value < opt_.imu_model_check_p_value;
  const std::string p_text = PValueText(result_.imu_model_score_p_value);
  if (result_.imu_model_misspecified) {
    std::snprintf(msg, sizeof msg,
                  "the IMU shows scale/misalignment errors the calibrated model cannot represent (score test "
                  "chi^2 = %.0f on %d dof, p %s): T_BS may be biased by several standard deviations; rerun "
                  "with the scale-misalignment IMU model (--imu-model scale-misalignment or auto)",
                  stat, result_.imu_model_score_dof, p_text.c_str());
  } else {
    std::snprintf(msg, sizeof msg,
                  "no scale/misalignment errors visible to the score test (chi^2 = %.1f on %d dof, p %s)",
                  stat, result_.imu_model_score_dof, p_text.c_str());
  }
  result_.imu_model_check = msg;
}

template <int N>
void Solver<N>::TargetScaleTest(const MarginalInformation& m, const std::vector<double*>& estimated) {
  // A target s times the size target.yaml states makes every camera-derived position 1/s of the
  // truth; the accelerometer then sees s times the spline's acceleration. Score test of s = 1
  // (chi^2, 1 dof) with the solution's estimated quantities free, and the Gauss-Newton estimate
  // of s from it. Named only when it rejects and s is further than max_target_scale_error from
  // 1 (an accelerometer scale error of a few 1e-3 is visible to the test but is not a target
  // error); checked before the IMU model is, so that an IMU model never absorbs it.
  // The white form decides here: a target of the wrong size makes the calibrated fit's residuals
  // grossly and smoothly wrong (accelerometer residuals of 15 sigma), and the Newey-West
  // variance estimated from them grows with the very error tested (the robust form missed a
  // target twice its size in simulation). The IMU model test, which looks for errors of a few
  // 1e-3, keeps its power in the robust form and uses it.
  // With scale-misalignment and |g| estimated the accelerometer sees k s (dynamic part) and k |g|
  // (static part, GravityMagnitudeEstimated), k its common scale: s = 1 is untestable there
  // (k, s, |g| -> c k, s / c, |g| / c fits alike), and a target s times its stated size shows as
  // |g| = g_given / s instead. So the test compares |g| with the given value: s = g_given / |g|,
  // std s sd(|g|) / |g| (sd from the white information, as above), chi^2 = ((|g| - g_given) /
  // sd)^2 on 1 dof; named as above when it rejects and |s - 1| > max_target_scale_error (a 5 %
  // error: Earth's gravity varies by 0.5 %).
  if (model_ == ImuModel::kScaleMisalignment && GravityMagnitudeEstimated()) {
    const std::vector<int> cols = m.Columns(std::vector<const double*>(estimated.begin(), estimated.end()));
    std::vector<const double*> before;
    for (double* b : estimated) {
      if (b == gravity_magnitude_) break;
      before.push_back(b);
    }
    const int k = static_cast<int>(m.Columns(before).size());
    const double var = InverseInformation(m.S(cols, cols))(k, k);
    const double g = gravity_magnitude_[0],
                 sd = var > 0 ? std::sqrt(var) : std::numeric_limits<double>::infinity();
    result_.target_scale = opt_.gravity_magnitude / g;
    result_.target_scale_std = result_.target_scale * sd / g;
    result_.target_scale_score = std::pow((g - opt_.gravity_magnitude) / sd, 2);
  } else {
    const Score s = ScoreOf(m, {target_scale_}, estimated);
    result_.target_scale_score = s.statistic_white;
    result_.target_scale = 1.0 + s.step[0];
    const double info = s.information(0, 0);
    result_.target_scale_std = info > 0 ? 1.0 / std::sqrt(info) : std::numeric_limits<double>::infinity();
  }
  result_.target_scale_p_value = imu::ChiSquareUpperTail(result_.target_scale_score, 1);
  result_.target_scale_wrong = result_.target_scale_p_value < opt_.imu_model_check_p_value &&
                               std::abs(result_.target_scale - 1.0) > opt_.max_target_scale_error;
  result_.target_scale_check = TargetScaleMessage();
}

template <int N>
std::string Solver<N>::TargetScaleMessage() const {
  const double s = result_.target_scale;
  char msg[400];
  if (result_.target_scale_wrong) {
    std::snprintf(
        msg, sizeof msg,
        "the target appears %.*fx the size in target.yaml: check tagSize (or squareSize) and tagSpacing "
        "(the accelerometer contradicts the metric scale of the camera poses: estimated scale %.4f, "
        "score test chi^2 = %.0f on 1 dof, p %s)",
        s < 10 ? 1 : 0, s, s, result_.target_scale_score, PValueText(result_.target_scale_p_value).c_str());
  } else {
    std::snprintf(msg, sizeof msg, "the target size agrees with the accelerometer (scale %.4f +- %.4f)", s,
                  result_.target_scale_std);
  }
  return msg;
}

template <int N>
Eigen::MatrixXd Solver<N>::InvertInformation(const MarginalInformation& m, const std::vector<double*>& blocks,
                                             std::map<const double*, int>* column) {
  // The columns of `blocks` (in that order), and the inverse of their information with every
  // direction below 1e-12 of the largest eigenvalue reported as unobservable (and left out).
  std::vector<int> cols;
  for (double* b : blocks) {
    (*column)[b] = static_cast<int>(cols.size());
    const std::vector<int> own = m.Columns(b);
    cols.insert(cols.end(), own.begin(), own.end());
  }
  std::vector<double> undetermined;
  const Eigen::MatrixXd cov = InverseInformation(m.S(cols, cols), &undetermined);
  for (const double ev : undetermined) {
    result_.trust.Fail("the calibration has an unobservable direction (information eigenvalue " +
                       std::to_string(ev) + ")");
  }
  return cov;
}

template <int N>
void Solver<N>::StoreCovariance(const Eigen::MatrixXd& cov, const std::map<const double*, int>& column) {
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cr = result_.cameras[c];
    const int oq = column.at(QBlock(c)), ot = column.at(TBlock(c));
    // Blocks are body_from_ref; body_from_cam = body_from_ref * ref_from_cam. A left
    // perturbation R_bref <- Exp(d) R_bref (the block's tangent) moves body_from_cam by the same
    // d, and its translation t_bc = R_bref t_refc + t_bref by -[R_bref t_refc]x d + dt.
    Eigen::Matrix<double, 6, 6> Jm = Eigen::Matrix<double, 6, 6>::Identity();
    const Eigen::Vector3d lever = QuatFromXyzw(QBlock(c)) * RefFromCam(c).translation;
    Jm.block<3, 3>(3, 0) = -so3::Hat<double>(lever);
    Eigen::Matrix<double, 6, 6> C;
    C.block<3, 3>(0, 0) = cov.block(oq, oq, 3, 3);
    C.block<3, 3>(0, 3) = cov.block(oq, ot, 3, 3);
    C.block<3, 3>(3, 0) = cov.block(ot, oq, 3, 3);
    C.block<3, 3>(3, 3) = cov.block(ot, ot, 3, 3);
    const Eigen::Matrix<double, 6, 6>& P = cr.body_from_sensor_covariance = Jm * C * Jm.transpose();
    cr.rotation_std = P.diagonal().head<3>().cwiseSqrt();
    cr.translation_std = P.diagonal().tail<3>().cwiseSqrt();
    cr.rotation_std_total = std::sqrt(P.block<3, 3>(0, 0).trace());
    cr.translation_std_total = std::sqrt(P.block<3, 3>(3, 3).trace());
    if (opt_.estimate_time_offset) {
      const int od = column.at(&cams_[c].offset);
      cr.time_offset_std_s = std::sqrt(cov(od, od));
    }
  }
  const int og = column.at(gravity_);
  result_.gravity_direction_std = cov.block(og, og, 2, 2).diagonal().cwiseSqrt();
  const auto gm = column.find(gravity_magnitude_);
  result_.gravity_magnitude_std = gm == column.end() ? 0.0 : std::sqrt(cov(gm->second, gm->second));
  if (column.count(mg_.data())) {
    const int om = column.at(mg_.data()), oa = column.at(ma_.data());
    const int ng = imu::NumMatrixParams(kShapes.gyro), na = imu::NumMatrixParams(kShapes.accel);
    result_.gyro_matrix_std = imu::EntryMatrix(kShapes.gyro, cov.diagonal().segment(om, ng).cwiseSqrt());
    result_.accel_matrix_std = imu::EntryMatrix(kShapes.accel, cov.diagonal().segment(oa, na).cwiseSqrt());
  }
}

template <int N>
void Solver<N>::Finish() {
  // Per-corner residuals at the solution, IMU predictions, excitation.
  const int m = imu_last_ - imu_first_ + 1;
  result_.imu_t_s.assign(imu_t_.begin() + imu_first_, imu_t_.begin() + imu_last_ + 1);
  result_.gyro_measured = in_.gyro.middleRows(imu_first_, m);
  result_.accel_measured = in_.accel.middleRows(imu_first_, m);
  result_.gyro_predicted.resize(m, 3);
  result_.accel_predicted.resize(m, 3);
  result_.gyro_bias.resize(m, 3);
  result_.accel_bias.resize(m, 3);
  const Eigen::Matrix3d Mg = imu::MatrixFromParams<double>(kShapes.gyro, mg_.data());
  const Eigen::Matrix3d Ma = imu::MatrixFromParams<double>(kShapes.accel, ma_.data());
  result_.gyro_matrix = Mg;
  result_.accel_matrix = Ma;
  const Eigen::Vector3d g_w = GravityInWorld(gravity_, gravity_magnitude_[0]);
  result_.gravity_in_target = g_w;
  result_.gravity_magnitude = gravity_magnitude_[0];
  result_.gravity_magnitude_estimated = GravityMagnitudeEstimated();
  Eigen::Vector3d w_sq = Eigen::Vector3d::Zero(), f_sum = Eigen::Vector3d::Zero(),
                  f_sq = Eigen::Vector3d::Zero();
  double sg = 0.0, sa = 0.0;
  for (int k = 0; k < m; ++k) {
    const double t = result_.imu_t_s[k];
    int seg = 0, bseg = 0;
    double u = 0.0, ub = 0.0;
    if (!grid_.Locate(t, N, &seg, &u) || !bias_grid_.Locate(t, kBiasOrder, &bseg, &ub)) {
      throw std::logic_error("CalibrateCameraImu: an IMU sample inside the spline span did not locate");
    }
    const double* pr[N];
    const double* pp[N];
    const double* pg[kBiasOrder];
    const double* pa[kBiasOrder];
    for (int j = 0; j < N; ++j) pr[j] = rot_[seg + j].data(), pp[j] = pos_[seg + j].data();
    for (int j = 0; j < kBiasOrder; ++j) pg[j] = bg_[bseg + j].data(), pa[j] = ba_[bseg + j].data();
    Eigen::Quaterniond q;
    Eigen::Vector3d w;
    spline::So3Segment<N>::template Evaluate<double>(pr, u, 1.0 / grid_.dt, &q, &w, nullptr);
    const Eigen::Vector3d acc = spline::RdSegment<N, 3>::template Evaluate<double>(pp, u, 1.0 / grid_.dt, 2);
    const Eigen::Vector3d bg =
        spline::RdSegment<kBiasOrder, 3>::template Evaluate<double>(pg, ub, 1.0 / bias_grid_.dt, 0);
    const Eigen::Vector3d ba =
        spline::RdSegment<kBiasOrder, 3>::template Evaluate<double>(pa, ub, 1.0 / bias_grid_.dt, 0);
    const Eigen::Vector3d f_b = q.conjugate() * (acc - g_w);
    result_.gyro_predicted.row(k) = (Mg * w + bg).transpose();
    result_.accel_predicted.row(k) = (Ma * f_b + ba).transpose();
    result_.gyro_bias.row(k) = bg.transpose();
    result_.accel_bias.row(k) = ba.transpose();
    sg += (result_.gyro_predicted.row(k) - result_.gyro_measured.row(k)).squaredNorm();
    sa += (result_.accel_predicted.row(k) - result_.accel_measured.row(k)).squaredNorm();
    w_sq += w.cwiseAbs2();
    f_sum += f_b;
    f_sq += f_b.cwiseAbs2();
  }
  result_.gyro_rms_sigma = std::sqrt(sg / (3.0 * m)) / sigma_g_;
  result_.accel_rms_sigma = std::sqrt(sa / (3.0 * m)) / sigma_a_;
  result_.gyro_bias_mean = result_.gyro_bias.colwise().mean().transpose();
  result_.accel_bias_mean = result_.accel_bias.colwise().mean().transpose();
  result_.rotation_excitation_rad_s = (w_sq / m).cwiseSqrt();
  result_.acceleration_excitation_m_s2 = (f_sq / m - (f_sum / m).cwiseAbs2()).cwiseMax(0.0).cwiseSqrt();

  result_.cameras.resize(cams_.size());
  std::vector<double*> blocks;
  for (size_t c = 0; c < cams_.size(); ++c) {
    auto& cs = cams_[c];
    auto& cr = result_.cameras[c];
    cr.name = in_.cameras[c].name;
    cr.body_from_sensor = BodyFromCam(c);
    cr.body_from_sensor_initial = Rigid3d(cs.q_bc_init, Eigen::Vector3d::Zero());
    cr.time_offset_s = cs.offset;
    cr.time_offset_initial_s = cs.offset_initial;
    cr.time_offset_correlation = cs.correlation;
    cr.pixel_sigma_px = cs.pixel_sigma_px;
    cr.num_frames = static_cast<int>(cs.frames.size());
    cr.num_frames_rejected = cs.rejected;
    cr.num_corners = cs.corners;
    cr.num_outliers = cs.outliers;
    std::vector<double> ts;
    std::vector<Eigen::Vector2d> res;
    double sum = 0.0;
    for (const auto& f : cs.frames) {
      const FrameGeometry<N> g = Geometry(c, f);
      FrameBlocks(c, g, &blocks);
      Quat<double> q;
      Vec3<double> t;
      if (!g.CamFromWorld(blocks.data(), &q, &t)) continue;
      for (size_t k = 0; k < f.points.size(); ++k) {
        Eigen::Vector2d pred;
        if (!in_.cameras[c].model.Project(q * f.points[k] + t, &pred)) continue;
        ts.push_back(f.t_cam);
        res.push_back(pred - f.uv[k]);
        sum += res.back().squaredNorm();
      }
    }
    cr.residual_t_s = ts;
    cr.residual_px.resize(static_cast<Eigen::Index>(res.size()), 2);
    for (size_t k = 0; k < res.size(); ++k)
      cr.residual_px.row(static_cast<Eigen::Index>(k)) = res[k].transpose();
    cr.reprojection_rms_px = res.empty() ? 0.0 : std::sqrt(sum / res.size());
  }
}

template <int N>
CameraImuResult Solver<N>::Run() {
  timer_.Begin("target poses (PnP)");
  result_.t0_ns = in_.imu_t_ns.front();
  imu_t_.resize(in_.imu_t_ns.size());
  std::vector<double> periods;
  for (size_t i = 0; i < imu_t_.size(); ++i) {
    imu_t_[i] = SecondsSince(in_.imu_t_ns[i], result_.t0_ns);
    if (i) periods.push_back(imu_t_[i] - imu_t_[i - 1]);
  }
  imu_dt_ = Median(periods);
  const imu::DiscreteImuNoise noise = imu::Discretise(in_.noise, imu_dt_);
  sigma_g_ = noise.gyro_sample_sigma;
  sigma_a_ = noise.accel_sample_sigma;
  result_.gyro_sigma = sigma_g_;
  result_.accel_sigma = sigma_a_;
  gravity_magnitude_[0] = opt_.gravity_magnitude;

  if (opt_.held.imu_matrices) {
    for (int k = 0; k < imu::NumMatrixParams(kShapes.gyro); ++k) {
      const std::array<int, 2> e = imu::MatrixEntry(kShapes.gyro, k);
      mg_[k] = opt_.held.gyro_matrix(e[0], e[1]);
    }
    for (int k = 0; k < imu::NumMatrixParams(kShapes.accel); ++k) {
      const std::array<int, 2> e = imu::MatrixEntry(kShapes.accel, k);
      ma_[k] = opt_.held.accel_matrix(e[0], e[1]);
    }
  }

  LoadFrames();
  timer_.Begin("time offset and rotation");
  InitialiseTimeAndRotation();
  timer_.Begin("spline initialisation");
  InitialiseSpline();
  timer_.Begin("trajectory solve");
  Solve(false);
  model_ =
      opt_.imu_model == ImuModel::kScaleMisalignment ? ImuModel::kScaleMisalignment : ImuModel::kCalibrated;
  timer_.Begin("full solve");
  ceres::Solver::Summary summary = Solve(true);
  if (summary.termination_type == ceres::FAILURE) result_.trust.Fail("the solver failed: " + summary.message);
  timer_.Begin("covariance");
  Finish();
  Covariance();
  // kAuto: a target of the wrong size is named first (an IMU model would absorb it into the
  // accelerometer scale); otherwise a rejected calibrated model is solved again, from its
  // solution, with scale-misalignment.
  const bool resolve =
      opt_.imu_model == ImuModel::kAuto && !result_.target_scale_wrong && result_.imu_model_misspecified;
  timer_.Replan(kNumStages + (resolve ? 2 : 0) + (result_.target_scale_wrong ? 1 : 0));
  if (resolve) {
    result_.calibrated_fit_available = true;
    for (size_t c = 0; c < cams_.size(); ++c)
      result_.calibrated_fit_body_from_sensor.push_back(BodyFromCam(c));
    result_.calibrated_fit_gyro_rms_sigma = result_.gyro_rms_sigma;
    result_.calibrated_fit_accel_rms_sigma = result_.accel_rms_sigma;
    result_.calibrated_fit_cost = result_.final_cost;
    result_.trust = Trust();
    model_ = ImuModel::kScaleMisalignment;
    timer_.Begin("full solve (scale-misalignment)");
    summary = Solve(true);
    if (summary.termination_type == ceres::FAILURE)
      result_.trust.Fail("the solver failed: " + summary.message);
    timer_.Begin("covariance (scale-misalignment)");
    Finish();
    Covariance();
  }
  if (result_.target_scale_wrong) {
    // The one-step estimate from a solution that bent to the wrong scale falls short of it:
    // solve again with the scale free to name it (the result is untrusted either way).
    // With more than one camera the metric chain between them disagrees with the target's units
    // too: it is rescaled by 1 / s (a fixed point over a few solves).
    timer_.Begin("target scale");
    estimate_target_scale_ = true;
    gravity_magnitude_[0] = opt_.gravity_magnitude;  // held there: the scale is measured against it
    for (int round = 0; round < 4; ++round) {
      const double before = target_scale_[0];
      Solve(true);
      chain_scale_ = 1.0 / target_scale_[0];
      if (cams_.size() < 2 || opt_.refine_camera_chain || std::abs(target_scale_[0] - before) < 1e-3) break;
    }
    result_.target_scale = target_scale_[0];
    result_.target_scale_check = TargetScaleMessage();
  }
  result_.imu_model = model_;
  result_.stage_seconds = timer_.Finish();

  if (result_.target_scale_wrong) result_.trust.Fail(result_.target_scale_check);
  if (model_ == ImuModel::kCalibrated && result_.imu_model_misspecified && !result_.target_scale_wrong) {
    result_.trust.Warn(result_.imu_model_check);
  }
  CheckObservability();
  return result_;
}

// Observability and trust: rotational excitation per body axis, and each standard deviation
// against its limit.
template <int N>
void Solver<N>::CheckObservability() {
  const char* axes = "xyz";
  for (int k = 0; k < 3; ++k) {
    if (result_.rotation_excitation_rad_s[k] < opt_.min_rotation_excitation_rad_s) {
      std::ostringstream s;
      s << "rotation about the body " << axes[k] << " axis is not excited (rms rate "
        << result_.rotation_excitation_rad_s[k]
        << " rad/s, expected >= " << opt_.min_rotation_excitation_rad_s << ")";
      result_.trust.Fail(s.str());
    }
  }
  for (const auto& cr : result_.cameras) {
    std::ostringstream s;
    const double rotation_deg = cr.rotation_std_total * kDegPerRad,
                 translation_mm = cr.translation_std_total * 1e3;
    if (rotation_deg > opt_.max_rotation_std_deg) {
      s << cr.name << ": rotation std " << rotation_deg << " deg > " << opt_.max_rotation_std_deg << "; ";
    }
    if (translation_mm > opt_.max_translation_std_mm) {
      s << cr.name << ": translation std " << translation_mm << " mm > " << opt_.max_translation_std_mm
        << "; ";
    }
    if (opt_.estimate_time_offset && cr.time_offset_std_s > opt_.max_time_offset_std_s) {
      s << cr.name << ": time offset std " << cr.time_offset_std_s << " s > " << opt_.max_time_offset_std_s
        << "; ";
    }
    if (!s.str().empty()) result_.trust.Fail("not observable: " + s.str().substr(0, s.str().size() - 2));
  }
}

}  // namespace

double EstimateTimeOffsetByCorrelation(const std::vector<double>& imu_t_s, const Eigen::MatrixX3d& gyro,
                                       const std::vector<double>& cam_t_s, const std::vector<double>& cam_dt,
                                       const std::vector<double>& cam_rate_norm, double max_offset_s,
                                       double* peak) {
  if (imu_t_s.size() < 2 || cam_t_s.size() != cam_dt.size() || cam_t_s.size() != cam_rate_norm.size()) {
    throw std::invalid_argument("EstimateTimeOffsetByCorrelation: inconsistent sizes");
  }
  const GyroIntegral gi(imu_t_s, gyro);
  // NCC(d) over the camera intervals whose shifted copy [t - dt/2 + d, t + dt/2 + d] lies in the
  // IMU span, on a 1 ms grid, then a parabola through the best three.
  const double step = 1e-3;
  const int n = static_cast<int>(std::ceil(max_offset_s / step));
  std::vector<double> score(2 * n + 1, -2.0);
  for (int k = -n; k <= n; ++k) {
    const double d = k * step;
    double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    int cnt = 0;
    for (size_t i = 0; i < cam_t_s.size(); ++i) {
      Eigen::Vector3d g;
      if (!gi.Mean(cam_t_s[i] - 0.5 * cam_dt[i] + d, cam_t_s[i] + 0.5 * cam_dt[i] + d, &g)) continue;
      const double x = cam_rate_norm[i], y = g.norm();
      sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y, ++cnt;
    }
    if (static_cast<size_t>(cnt) < std::max<size_t>(10, cam_t_s.size() / 2)) continue;
    const double cov = sxy - sx * sy / cnt, vx = sxx - sx * sx / cnt, vy = syy - sy * sy / cnt;
    if (vx > 0 && vy > 0) score[k + n] = cov / std::sqrt(vx * vy);
  }
  const int best = static_cast<int>(std::max_element(score.begin(), score.end()) - score.begin());
  if (score[best] <= -2.0) throw std::runtime_error("time offset: the camera and IMU spans do not overlap");
  double frac = 0.0;
  if (best > 0 && best < 2 * n && score[best - 1] > -2.0 && score[best + 1] > -2.0) {
    const double a = score[best - 1], b = score[best], c = score[best + 1];
    const double den = a - 2 * b + c;
    if (den < 0) frac = std::clamp(0.5 * (a - c) / den, -0.5, 0.5);
  }
  if (peak) *peak = score[best];
  return (best - n + frac) * step;
}

CameraImuResult CalibrateCameraImu(const CameraImuInput& in, const CameraImuOptions& opt,
                                   const RunHooks& hooks) {
  opt.Check();
  auto fail = [](const std::string& m) { throw std::invalid_argument("CalibrateCameraImu: " + m); };
  const size_t m = in.imu_t_ns.size();
  if (m < 100) fail("fewer than 100 IMU samples");
  if (static_cast<size_t>(in.gyro.rows()) != m || static_cast<size_t>(in.accel.rows()) != m) {
    fail("gyro/accel rows differ from the number of IMU stamps");
  }
  for (size_t i = 1; i < m; ++i) {
    if (in.imu_t_ns[i] <= in.imu_t_ns[i - 1])
      fail("IMU stamps not strictly increasing at row " + std::to_string(i));
  }
  if (!in.gyro.allFinite() || !in.accel.allFinite()) fail("IMU values not finite");
  try {
    imu::CheckImuNoise(in.noise);
  } catch (const std::invalid_argument& e) {
    fail(e.what());
  }
  if (in.cameras.empty()) fail("no cameras");
  if (!opt.held.body_from_sensor.empty() && opt.held.body_from_sensor.size() != in.cameras.size()) {
    fail("options.held.body_from_sensor has " + std::to_string(opt.held.body_from_sensor.size()) +
         " transforms for " + std::to_string(in.cameras.size()) + " cameras");
  }
  if (!opt.held.time_offset_s.empty() && opt.held.time_offset_s.size() != in.cameras.size()) {
    fail("options.held.time_offset_s has " + std::to_string(opt.held.time_offset_s.size()) + " offsets for " +
         std::to_string(in.cameras.size()) + " cameras");
  }
  if (in.target_points.empty()) fail("no target points");
  for (const auto& c : in.cameras) {
    if (c.t_ns.size() != c.corner_id.size() || static_cast<size_t>(c.uv.rows()) != c.t_ns.size()) {
      fail("camera " + c.name + ": detection columns differ in length");
    }
    for (int id : c.corner_id) {
      if (id < 0 || static_cast<size_t>(id) >= in.target_points.size()) {
        fail("camera " + c.name + ": corner id " + std::to_string(id) + " outside the target (0.." +
             std::to_string(in.target_points.size() - 1) + ")");
      }
    }
    if (!c.uv.allFinite()) fail("camera " + c.name + ": pixel coordinates not finite");
  }
  // Two instantiations only: each costs minutes of compile time (Jet-heavy templates).
  if (opt.spline_order == 4) return Solver<4>(in, opt, hooks).Run();
  return Solver<6>(in, opt, hooks).Run();
}

std::string CameraImuResult::BriefReport() const {
  std::ostringstream s;
  s.precision(6);
  for (const auto& c : cameras) {
    const Eigen::Vector3d t = c.body_from_sensor.translation;
    s << c.name << ": t_BS = [" << t.transpose() << "] m, rot std " << c.rotation_std_total * kDegPerRad
      << " deg, trans std " << c.translation_std_total * 1e3 << " mm, time offset " << c.time_offset_s * 1e3
      << " +- " << c.time_offset_std_s * 1e3 << " ms, reprojection rms " << c.reprojection_rms_px << " px ("
      << c.num_frames << " frames)\n";
  }
  s << "imu: gyro rms " << gyro_rms_sigma << " sigma, accel rms " << accel_rms_sigma << " sigma, gravity ["
    << gravity_in_target.transpose() << "]\n";
  for (const auto& p : trust.problems) s << "problem: " << p << "\n";
  for (const auto& w : trust.warnings) s << "warning: " << w << "\n";
  return s.str();
}

}  // namespace eurocalib::solvers
