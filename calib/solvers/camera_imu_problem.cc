// The camera-IMU solver's frames, initialisation and least-squares problem (camera_imu_internal.h):
// the target pose of each frame, the time offset and rotation from the gyroscope, the spline's
// start, and the parameter and residual blocks. The only file of the solver that instantiates
// the autodiff residual functors (camera_imu_residuals.h): each costs tens of seconds to compile.
#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <stdexcept>

#include <ceres/ceres.h>
#include <ceres/dynamic_autodiff_cost_function.h>
#include <ceres/manifold.h>

#include "calib/core/kabsch.h"
#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/core/thread_pool.h"
#include "calib/imu/imu_noise.h"
#include "calib/solvers/camera_imu_internal.h"
#include "calib/solvers/camera_imu_residuals_analytic.h"
#include "calib/solvers/pose_init.h"

namespace eurocalib::solvers {

namespace camera_imu_internal {
namespace {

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
  // hint (optional): where the last of a sequence of nearby queries fell; the first sample
  // after t is found by walking from it (the same index as upper_bound, found in a few steps
  // when the queries advance in small increments, as the offset search's do).
  Eigen::Vector3d At(double t, size_t* hint = nullptr) const {
    size_t i;
    if (hint) {
      i = std::min(*hint, t_.size());
      while (i < t_.size() && t_[i] <= t) ++i;
      while (i > 0 && t_[i - 1] > t) --i;
      *hint = i;
    } else {
      i = static_cast<size_t>(std::upper_bound(t_.begin(), t_.end(), t) - t_.begin());
    }
    i = std::clamp<size_t>(i, 1, t_.size() - 1);
    const double a = (t - t_[i - 1]) / (t_[i] - t_[i - 1]);
    return ((1.0 - a) * g_.row(i - 1) + a * g_.row(i)).transpose();
  }
  // hints: two At hints, for a and for b.
  bool Mean(double a, double b, Eigen::Vector3d* mean, size_t* hints = nullptr) const {
    if (a < begin() || b > end() || b <= a) return false;
    *mean = (At(b, hints ? hints + 1 : nullptr) - At(a, hints)) / (b - a);
    return true;
  }

 private:
  const std::vector<double>& t_;
  Eigen::MatrixX3d g_;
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

// EstimateFramePose of every frame on `threads` workers (each frame on its own, so the result
// does not depend on them): the frames with a pose, in their order; the others counted.
std::vector<FrameObs> EstimateFramePoses(const CameraModel& model, int min_corners, int threads,
                                         std::vector<FrameObs> frames, int* rejected) {
  std::vector<FrameObs> kept;
  RunOrdered<std::optional<FrameObs>>(
      static_cast<int>(frames.size()), threads, 64,
      [&](int i, int) -> std::optional<FrameObs> {
        FrameObs f = std::move(frames[i]);
        if (!EstimateFramePose(model, min_corners, &f)) return std::nullopt;
        return f;
      },
      [&](int, std::optional<FrameObs>&& f) {
        if (f)
          kept.push_back(std::move(*f));
        else
          ++*rejected;
        return true;
      });
  return kept;
}

}  // namespace

template <int N>
void Solver<N>::LoadFrames() {
  const TimestampNs t0 = in_.imu_t_ns.front();
  cams_.resize(in_.cameras.size());
  for (size_t c = 0; c < in_.cameras.size(); ++c) {
    const auto& cam = in_.cameras[c];
    auto& cs = cams_[c];
    std::map<TimestampNs, std::vector<int>> rows;
    for (size_t i = 0; i < cam.t_ns.size(); ++i) rows[cam.t_ns[i]].push_back(static_cast<int>(i));
    std::vector<FrameObs> all;
    for (const auto& [t_ns, idx] : rows) {
      FrameObs f;
      f.t_cam = SecondsSince(t_ns, t0);
      for (int i : idx) {
        f.points.push_back(in_.target_points[cam.corner_id[i]]);
        f.uv.push_back(cam.uv.row(i).transpose());
      }
      all.push_back(std::move(f));
    }
    cs.frames = EstimateFramePoses(cam.model, opt_.min_corners_per_frame, opt_.num_threads, std::move(all),
                                   &cs.rejected);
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
    std::vector<FrameObs> inliers;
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
      inliers.push_back(std::move(g));
    }
    cs.frames = EstimateFramePoses(cam.model, opt_.min_corners_per_frame, opt_.num_threads,
                                   std::move(inliers), &cs.rejected);
    double sum_sq = 0.0;
    long dof = 0;
    for (const auto& g : cs.frames) {
      sum_sq += g.sum_sq_px;
      dof += 2 * static_cast<long>(g.points.size()) - 6;
      cs.corners += static_cast<int>(g.points.size());
    }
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
                                                  &cs.correlation, opt_.num_threads);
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
    const ImuFunctor<N> f{u,
                          1.0 / grid_.dt,
                          ub,
                          1.0 / bias_grid_.dt,
                          in_.gyro.row(i).transpose(),
                          in_.accel.row(i).transpose(),
                          1.0 / sigma_g_,
                          1.0 / sigma_a_,
                          imu_matrices};
    // ImuCost's blocks, then its gyro rows and its accel rows as two residual blocks.
    std::vector<double*> blocks;
    for (int j = 0; j < N; ++j) blocks.push_back(rot_[seg + j].data());
    for (int j = 0; j < N; ++j) blocks.push_back(pos_[seg + j].data());
    for (int j = 0; j < kBiasOrder; ++j) blocks.push_back(bg_[bseg + j].data());
    for (int j = 0; j < kBiasOrder; ++j) blocks.push_back(ba_[bseg + j].data());
    blocks.push_back(gravity_), blocks.push_back(gravity_magnitude_);
    if (imu_matrices)
      blocks.push_back(mg_.data()), blocks.push_back(ma_.data()), blocks.push_back(target_scale_);
    for (const bool accel : {false, true}) {
      std::vector<double*> held;
      for (size_t b = 0; b < blocks.size(); ++b) {
        if (ImuRowsCost<N>::Holds(static_cast<int>(b), accel)) held.push_back(blocks[b]);
      }
      problem->AddResidualBlock(new ImuRowsCost<N>(f, accel), nullptr, held);
    }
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
    ceres::CostFunction* cost;
    if (opt_.exact_reprojection) {
      auto* fn = new FrameCornersFunctor<N>();
      static_cast<FrameGeometry<N>&>(*fn) = g;
      fn->model = in_.cameras[c].model;
      fn->points = &f.points;
      fn->uv = &f.uv;
      fn->inv_sigma = 1.0 / cs.pixel_sigma_px;
      auto* dc = new ceres::DynamicAutoDiffCostFunction<FrameCornersFunctor<N>, kStride>(fn);
      dc->SetNumResiduals(2 * static_cast<int>(f.points.size()));
      for (int j = 0; j < 2 * kKnots; ++j) dc->AddParameterBlock(j < kKnots ? 4 : 3);
      dc->AddParameterBlock(4);
      dc->AddParameterBlock(3);
      dc->AddParameterBlock(1);
      cost = dc;
    } else {
      FramePoseFunctor<N> fn;
      static_cast<FrameGeometry<N>&>(fn) = g;
      fn.q_hat = f.cam_from_target.rotation;
      fn.t_hat = f.cam_from_target.translation;
      const Eigen::Matrix<double, 6, 6> H = f.information / (cs.pixel_sigma_px * cs.pixel_sigma_px);
      Eigen::LLT<Eigen::Matrix<double, 6, 6>> llt(H);
      fn.Lt = llt.matrixU();            // H = U^T U, so L^T = U
      cost = new FramePoseCost<N>(fn);  // hand-written Jacobians (camera_imu_residuals_analytic.h)
    }
    problem->AddResidualBlock(cost, nullptr, blocks);
    *num_rows += cost->num_residuals();
  }
  return ResidualRows::Range(first, *num_rows);
}

// The members the solver's other files call.
template void Solver<4>::LoadFrames();
template void Solver<4>::InitialiseTimeAndRotation();
template void Solver<4>::InitialiseSpline();
template ProblemLayout Solver<4>::BuildProblem(ceres::Problem*, const ProblemSpec&);
template bool Solver<4>::GravityMagnitudeEstimated() const;
template FrameGeometry<4> Solver<4>::Geometry(size_t, const FrameObs&) const;
template void Solver<4>::FrameBlocks(size_t, const FrameGeometry<4>&, std::vector<double*>*);
template void Solver<6>::LoadFrames();
template void Solver<6>::InitialiseTimeAndRotation();
template void Solver<6>::InitialiseSpline();
template ProblemLayout Solver<6>::BuildProblem(ceres::Problem*, const ProblemSpec&);
template bool Solver<6>::GravityMagnitudeEstimated() const;
template FrameGeometry<6> Solver<6>::Geometry(size_t, const FrameObs&) const;
template void Solver<6>::FrameBlocks(size_t, const FrameGeometry<6>&, std::vector<double*>*);

}  // namespace camera_imu_internal

using camera_imu_internal::GyroIntegral;

double EstimateTimeOffsetByCorrelation(const std::vector<double>& imu_t_s, const Eigen::MatrixX3d& gyro,
                                       const std::vector<double>& cam_t_s, const std::vector<double>& cam_dt,
                                       const std::vector<double>& cam_rate_norm, double max_offset_s,
                                       double* peak, int threads) {
  if (imu_t_s.size() < 2 || cam_t_s.size() != cam_dt.size() || cam_t_s.size() != cam_rate_norm.size()) {
    throw std::invalid_argument("EstimateTimeOffsetByCorrelation: inconsistent sizes");
  }
  const GyroIntegral gi(imu_t_s, gyro);
  // NCC(d) over the camera intervals whose shifted copy [t - dt/2 + d, t + dt/2 + d] lies in the
  // IMU span, on a 1 ms grid (each shift on its own, on `threads` workers), then a parabola
  // through the best three.
  const double step = 1e-3;
  const int n = static_cast<int>(std::ceil(max_offset_s / step));
  std::vector<double> score(2 * n + 1, -2.0);
  RunOrdered<double>(
      2 * n + 1, threads, 64,
      [&](int job, int) {
        const double d = (job - n) * step;
        double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
        int cnt = 0;
        size_t hints[2] = {0, 0};
        for (size_t i = 0; i < cam_t_s.size(); ++i) {
          Eigen::Vector3d g;
          if (!gi.Mean(cam_t_s[i] - 0.5 * cam_dt[i] + d, cam_t_s[i] + 0.5 * cam_dt[i] + d, &g, hints))
            continue;
          const double x = cam_rate_norm[i], y = g.norm();
          sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y, ++cnt;
        }
        if (static_cast<size_t>(cnt) < std::max<size_t>(10, cam_t_s.size() / 2)) return -2.0;
        const double cov = sxy - sx * sy / cnt, vx = sxx - sx * sx / cnt, vy = syy - sy * sy / cnt;
        return vx > 0 && vy > 0 ? cov / std::sqrt(vx * vy) : -2.0;
      },
      [&](int job, double&& v) {
        score[job] = v;
        return true;
      });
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

}  // namespace eurocalib::solvers
