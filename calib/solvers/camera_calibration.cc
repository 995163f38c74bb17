#include "calib/solvers/camera_calibration.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/camera/reprojection_cost.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"
#include "calib/core/thread_pool.h"
#include "calib/solvers/camera_calibration_bundle.h"
#include "calib/solvers/camera_calibration_linalg.h"
#include "calib/solvers/pose_init.h"

namespace eurocalib::solvers {

void CameraCalibrationOptions::Check() const {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("CameraCalibrationOptions." + what);
  };
  if (min_corners_per_frame < 4) fail("min_corners_per_frame must be >= 4");
  if (min_frames < 1) fail("min_frames must be >= 1");
  if (min_shared_frames < 1) fail("min_shared_frames must be >= 1");
  if (max_init_frames < 3) fail("max_init_frames must be >= 3");
  if (!(huber_px > 0)) fail("huber_px must be > 0");
  if (!(outlier_sigmas > 0)) fail("outlier_sigmas must be > 0");
  if (!(outlier_min_px >= 0)) fail("outlier_min_px must be >= 0");
  if (!(max_pose_rms_px > 0)) fail("max_pose_rms_px must be > 0");
  if (coverage_grid < 1) fail("coverage_grid must be >= 1");
  if (!(min_coverage >= 0 && min_coverage <= 1)) fail("min_coverage must be in [0, 1]");
  if (!(min_scaled_rcond >= 0)) fail("min_scaled_rcond must be >= 0");
  if (!(max_relative_focal_std > 0)) fail("max_relative_focal_std must be > 0");
  if (max_iterations < 1) fail("max_iterations must be >= 1");
  if (uncertainty_grid_width < 2 || uncertainty_grid_width > 2000)
    fail("uncertainty_grid_width must be in [2, 2000]");
}

std::string CameraCalibrationResult::BriefReport() const {
  std::ostringstream s;
  for (const CalibratedCamera& c : cameras) {
    const auto& p = c.model.params;
    const CameraCalibrationStats& st = c.stats;
    s << c.name << ": rms " << st.reprojection_rms_px << " px, frames " << st.frames_used << " (+"
      << st.frames_rejected << " rejected), corners " << st.corners_used << " (+" << st.corners_rejected
      << " rejected), f " << p[0] << " " << p[1] << ", c " << p[2] << " " << p[3] << "\n";
  }
  for (size_t c = 1; c < cameras.size(); ++c) {
    s << cameras[c].name << "_from_" << cameras[0].name << ": t "
      << cameras[c].cam_from_cam0.translation.transpose() << " m\n";
  }
  for (const auto& p : trust.problems) s << "problem: " << p << "\n";
  for (const auto& w : trust.warnings) s << "warning: " << w << "\n";
  return s.str();
}

bool FocalFromHomographies(const std::vector<Eigen::Matrix3d>& homographies, double cu, double cv, double* fu,
                           double* fv) {
  // Work in units of s px so that the unknowns x = (s/fu)^2, y = (s/fv)^2 are of order one.
  const double s = std::max(1.0, std::abs(cu) + std::abs(cv));
  Eigen::Matrix3d T;
  T << 1 / s, 0, -cu / s, 0, 1 / s, -cv / s, 0, 0, 1;
  std::vector<Eigen::Vector3d> rows;  // a * x + b * y + c = 0
  for (const auto& H : homographies) {
    const Eigen::Matrix3d A = (T * H).normalized();  // one scale: |r1| = |r2| needs both columns
    const Eigen::Vector3d a1 = A.col(0), a2 = A.col(1);
    // r1 . r2 = 0 and |r1|^2 = |r2|^2 with r = K^-1 a.
    Eigen::Vector3d e1(a1.x() * a2.x(), a1.y() * a2.y(), a1.z() * a2.z());
    Eigen::Vector3d e2(a1.x() * a1.x() - a2.x() * a2.x(), a1.y() * a1.y() - a2.y() * a2.y(),
                       a1.z() * a1.z() - a2.z() * a2.z());
    for (Eigen::Vector3d e : {e1, e2}) {
      const double n = e.norm();
      if (n > 1e-12 && std::isfinite(n)) rows.push_back(e / n);
    }
  }
  auto plausible = [](double x) { return std::isfinite(x) && x > 1e-4 && x < 1e4; };
  if (rows.size() >= 2) {
    Eigen::MatrixXd M(rows.size(), 2);
    Eigen::VectorXd b(rows.size());
    for (size_t i = 0; i < rows.size(); ++i) {
      M(i, 0) = rows[i].x();
      M(i, 1) = rows[i].y();
      b(i) = -rows[i].z();
    }
    const Eigen::Vector2d xy = camera_calibration_internal::LeastSquares2(M, b);
    if (plausible(xy.x()) && plausible(xy.y()) && xy.x() / xy.y() < 4 && xy.y() / xy.x() < 4) {
      *fu = s / std::sqrt(xy.x());
      *fv = s / std::sqrt(xy.y());
      return true;
    }
  }
  // One focal length (fu = fv): x (a + b) + c = 0.
  double num = 0.0, den = 0.0;
  for (const auto& e : rows) {
    const double a = e.x() + e.y();
    num += -a * e.z();
    den += a * a;
  }
  if (den > 0 && plausible(num / den)) {
    *fu = *fv = s / std::sqrt(num / den);
    return true;
  }
  return false;
}

namespace {

using Clock = std::chrono::steady_clock;

struct Pair {            // the corners of frame f in camera c
  std::vector<int> obs;  // global observation indices
  bool pnp_ok = false;
  Rigid3d cam_from_target;
  bool used = false;
};

void ToPose6(const Rigid3d& t, double* pose) {
  const Eigen::Matrix3d R = t.rotation.toRotationMatrix();
  ceres::RotationMatrixToAngleAxis(ceres::ColumnMajorAdapter3x3(R.data()), pose);
  for (int k = 0; k < 3; ++k) pose[3 + k] = t.translation[k];
}
Rigid3d FromPose6(const double* pose) {
  Eigen::Matrix3d R;
  ceres::AngleAxisToRotationMatrix(pose, ceres::ColumnMajorAdapter3x3(R.data()));
  return Rigid3d(Eigen::Quaterniond(R), Eigen::Vector3d(pose[3], pose[4], pose[5]));
}

// Indices 0..n-1 thinned to at most k, evenly spread.
std::vector<int> Spread(int n, int k) {
  std::vector<int> out;
  if (n <= k) {
    out.resize(n);
    std::iota(out.begin(), out.end(), 0);
    return out;
  }
  for (int i = 0; i < k; ++i) out.push_back(static_cast<int>((static_cast<long long>(i) * n) / k));
  return out;
}

class Calibrator {
 public:
  Calibrator(const std::vector<CameraObservations>& cameras,
             const std::vector<Eigen::Vector3d>& target_points, const CameraCalibrationOptions& options,
             const RunHooks& hooks)
      : in_(cameras),
        points_(target_points),
        opt_(options),
        C_(static_cast<int>(cameras.size())),
        hooks_(hooks),
        timer_(hooks, /*num_stages=*/7) {}

  CameraCalibrationResult Run();

 private:
  void Index();
  // Every camera's intrinsics and PnP poses, the cameras on parallel threads: each touches only
  // its own frames and parameters and runs its own single-threaded solves, so the result is that
  // of the cameras one after another, bit for bit.
  void InitCameras();
  // Why camera c cannot be initialised go to `problems` (the trust report's, in camera order);
  // its solves run under `hooks`.
  void InitCamera(int c, std::vector<std::string>* problems, const RunHooks& hooks);
  void InitExtrinsics(int c);
  // Joint solve over the used pairs and inlier corners; loss_scale <= 0 means squared loss.
  bool SolveJoint(double loss_scale);
  // One Ceres solve of a camera's stage-2 problem with the target poses eliminated first
  // (Schur: `poses` in group 0, the camera blocks in group 1), under `hooks`, to the looser
  // tolerances of a solve that only starts a later one. Adds its iterations to the result.
  ceres::Solver::Summary Solve(ceres::Problem* problem, const std::vector<double*>& poses,
                               const std::vector<double*>& cameras, const RunHooks& hooks);
  void ComputeResiduals();
  void OutlierPass();
  void Covariance();
  void Stats();
  // Fills u for points at distance (m) along each ray; distance inf: points at infinity.
  // intrinsics_only: the intrinsics' marginal covariance alone (rays fixed in the camera, no
  // frame or extrinsic term), which does not depend on the distance.
  void ProjectionUncertaintyMap(int c, double distance, ProjectionUncertainty* out,
                                bool intrinsics_only = false);
  double MedianTargetDistance(int c) const;
  std::vector<Eigen::Vector2d> Uv(const std::vector<int>& obs) const {
    std::vector<Eigen::Vector2d> v;
    for (int i : obs) v.push_back(r_.obs_uv.row(i).transpose());
    return v;
  }
  std::vector<Eigen::Vector3d> Points(const std::vector<int>& obs) const {
    std::vector<Eigen::Vector3d> v;
    for (int i : obs) v.push_back(points_[r_.obs_corner_id[i]]);
    return v;
  }
  // The corners `obs` of one camera in one frame as one block, Huber-robustified per corner at
  // `huber_px` when > 0 (camera/reprojection_cost.h).
  ceres::CostFunction* FrameCost(const std::vector<int>& obs, bool rig, double huber_px) const {
    std::vector<reprojection_internal::Observation> o;
    o.reserve(obs.size());
    for (int i : obs) o.push_back({opt_.model, points_[r_.obs_corner_id[i]], r_.obs_uv.row(i).transpose()});
    return new FrameTargetReprojectionCost(opt_.model, rig, huber_px, std::move(o));
  }
  Rigid3d CamFromCam0(int c) const {
    const auto& q = cam_[c].q;
    return Rigid3d(Eigen::Quaterniond(q[3], q[0], q[1], q[2]),
                   Eigen::Vector3d(cam_[c].t[0], cam_[c].t[1], cam_[c].t[2]));
  }
  int NumInliers(const Pair& p) const {
    int n = 0;
    for (int i : p.obs) n += r_.obs_inlier[i] ? 1 : 0;
    return n;
  }

  const std::vector<CameraObservations>& in_;
  const std::vector<Eigen::Vector3d>& points_;
  const CameraCalibrationOptions& opt_;
  const int C_;
  const RunHooks& hooks_;
  StageTimer timer_;
  std::atomic<int> iterations_{0};  // summed over the solves, whatever thread ran them
  int F_ = 0;
  CameraCalibrationResult r_;
  std::vector<std::vector<Pair>> pairs_;  // [camera][frame]
  // Per camera, in one contiguous vector: Ceres orders parameter blocks of a group by address,
  // so contiguous storage fixes the elimination order (and the bits of the result) across runs.
  struct CamParams {
    std::array<double, 8> k{};            // intrinsics
    std::array<double, 4> q{0, 0, 0, 1};  // cam_from_cam0 rotation, Eigen xyzw
    std::array<double, 3> t{};            // cam_from_cam0 translation
  };
  std::vector<CamParams> cam_;
  std::vector<std::array<double, 6>> poses_;  // cam0_from_target per frame
  // What the projection uncertainty needs of each frame of the covariance (step 6): its pose's
  // rotation R_f and right Jacobian J_r(w_f) (d pose point / d w_f = -R_f [x]x J_r), and the
  // blocks V_f^-1 and W_f V_f^-1 of the normal equations (unscaled: sigma^2 is applied later).
  struct FrameBlock {
    Eigen::Matrix3d R, Jr;
    Eigen::Vector3d t;
    Eigen::Matrix<double, 6, 6> V_inv;
    Eigen::MatrixXd W_V_inv;  // G x 6
  };
  std::vector<FrameBlock> frame_blocks_;
  camera_ba::NormalEquations normal_;  // of the last joint solve, at its solution
  // Frame f's share of a map point is A_f = M [X_f, I] with X_f = Q_f - [p_0]x P_f, P_f = R_f J_r,f
  // and Q_f = [t_f]x P_f (M and p_0 per point). Every sum over the frames the map needs is then a
  // product of per-point factors and these frame sums, so each point costs O(G), not O(F G).
  // With W_f^T = [Wt_f; Wb_f] (rotation, translation rows) and V_f = [V11 V12; V12^T V22]:
  struct FrameSums {
    Eigen::MatrixXd PWt, QWtWb;                      // 3 x G: sum P Wt, sum (Q Wt + Wb)
    Eigen::Matrix3d PVP, PVQ, QVQ, PV12, QV12, V22;  // sum P V11 P^T, P V11 Q^T, Q V11 Q^T, P V12, Q V12, V22
  };
  FrameSums SumFrameBlocks(int G) const;
};

Calibrator::FrameSums Calibrator::SumFrameBlocks(int G) const {
  FrameSums s;
  s.PWt.setZero(3, G);
  s.QWtWb.setZero(3, G);
  for (Eigen::Matrix3d* m : {&s.PVP, &s.PVQ, &s.QVQ, &s.PV12, &s.QV12, &s.V22}) m->setZero();
  for (const FrameBlock& b : frame_blocks_) {
    const Eigen::Matrix3d P = b.R * b.Jr;
    const Eigen::Matrix3d Q = so3::Hat<double>(b.t) * P;
    const auto Wt = b.W_V_inv.leftCols<3>().transpose();
    const auto Wb = b.W_V_inv.rightCols<3>().transpose();
    const Eigen::Matrix3d V11 = b.V_inv.topLeftCorner<3, 3>(), V12 = b.V_inv.topRightCorner<3, 3>();
    s.PWt.noalias() += P * Wt;
    s.QWtWb.noalias() += Q * Wt;
    s.QWtWb += Wb;
    s.PVP.noalias() += P * V11 * P.transpose();
    s.PVQ.noalias() += P * V11 * Q.transpose();
    s.QVQ.noalias() += Q * V11 * Q.transpose();
    s.PV12.noalias() += P * V12;
    s.QV12.noalias() += Q * V12;
    s.V22 += b.V_inv.bottomRightCorner<3, 3>();
  }
  return s;
}

void Calibrator::Index() {
  if (C_ == 0) throw std::invalid_argument("CalibrateCameras: no cameras");
  std::map<TimestampNs, int> frame_of;
  size_t total = 0;
  for (int c = 0; c < C_; ++c) {
    const auto& cam = in_[c];
    if (cam.width <= 0 || cam.height <= 0) {
      throw std::invalid_argument("CalibrateCameras: camera " + cam.name + " has no image size");
    }
    const auto& d = cam.detections;
    if (d.corner_id.size() != d.t_ns.size() || static_cast<size_t>(d.uv.rows()) != d.t_ns.size()) {
      throw std::invalid_argument("CalibrateCameras: camera " + cam.name +
                                  ": t_ns, corner_id and uv differ in length");
    }
    for (size_t i = 0; i < d.t_ns.size(); ++i) {
      const int id = d.corner_id[i];
      if (id < 0 || id >= static_cast<int>(points_.size())) {
        throw std::invalid_argument("CalibrateCameras: camera " + cam.name + ", corner " + std::to_string(i) +
                                    ": corner_id " + std::to_string(id) +
                                    " is not a point of the target (expected 0.." +
                                    std::to_string(points_.size() - 1) + ")");
      }
      if (!d.uv.row(i).allFinite()) {
        throw std::invalid_argument("CalibrateCameras: camera " + cam.name + ", corner " + std::to_string(i) +
                                    ": non-finite pixel coordinates");
      }
      frame_of.emplace(d.t_ns[i], 0);
    }
    total += d.t_ns.size();
  }
  for (const auto& p : points_) {
    if (std::abs(p.z()) > 1e-9)
      throw std::invalid_argument("CalibrateCameras: target points must have z = 0");
  }
  for (auto& kv : frame_of) {
    kv.second = F_++;
    r_.frame_t_ns.push_back(kv.first);
  }
  r_.obs_uv.resize(total, 2);
  r_.obs_residual.setConstant(total, 2, std::numeric_limits<double>::quiet_NaN());
  r_.obs_inlier.assign(total, true);
  pairs_.assign(C_, std::vector<Pair>(F_));
  int k = 0;
  for (int c = 0; c < C_; ++c) {
    const auto& d = in_[c].detections;
    for (size_t i = 0; i < d.t_ns.size(); ++i, ++k) {
      r_.obs_camera.push_back(c);
      r_.obs_t_ns.push_back(d.t_ns[i]);
      r_.obs_corner_id.push_back(d.corner_id[i]);
      r_.obs_uv.row(k) = d.uv.row(i);
      pairs_[c][frame_of[d.t_ns[i]]].obs.push_back(k);
    }
  }
}

void Calibrator::InitCameras() {
  // The cameras as jobs of the worker pool with this thread as worker 0: the caller's hooks are
  // called from this thread only (Python's can only stop a run from the thread that called it).
  // The other workers run silent and stop when this thread's hooks asked to, or when a camera
  // failed. The pool hands the problems over in camera order and rethrows the first camera's
  // error, as a serial run would.
  std::atomic<bool> stop{false};
  RunHooks silent;
  silent.interrupted = [&stop] { return stop.load(); };
  RunHooks here;
  here.progress = hooks_.progress;
  here.interrupted = [&] {
    if (!stop && hooks_.interrupted && hooks_.interrupted()) stop = true;
    return stop.load();
  };
  RunOrdered<std::vector<std::string>>(
      C_, 0, C_,
      [&](int c, int worker) {
        std::vector<std::string> problems;
        try {
          InitCamera(c, &problems, worker == 0 ? here : silent);
        } catch (...) {
          stop = true;
          throw;
        }
        return problems;
      },
      [&](int, std::vector<std::string>&& problems) {
        for (std::string& p : problems) r_.trust.Fail(std::move(p));
        return true;
      },
      Caller::kWorks);
}

void Calibrator::InitCamera(int c, std::vector<std::string>* problems, const RunHooks& hooks) {
  const auto& cam = in_[c];
  CameraModel model;
  model.type = opt_.model;
  model.width = cam.width;
  model.height = cam.height;
  // Principal point at the image centre; pixel centres at integers, so the centre is (w-1)/2.
  const double cu = 0.5 * (cam.width - 1), cv = 0.5 * (cam.height - 1);

  std::vector<int> frames;  // frames of camera c with enough corners
  for (int f = 0; f < F_; ++f) {
    if (static_cast<int>(pairs_[c][f].obs.size()) >= opt_.min_corners_per_frame) frames.push_back(f);
  }
  if (static_cast<int>(frames.size()) < 3) {
    problems->push_back(cam.name + ": only " + std::to_string(frames.size()) + " frames with at least " +
                        std::to_string(opt_.min_corners_per_frame) + " corners (expected at least 3)");
    return;
  }
  std::vector<int> subset;
  for (int i : Spread(static_cast<int>(frames.size()), opt_.max_init_frames)) subset.push_back(frames[i]);

  std::vector<Eigen::Matrix3d> Hs;
  for (int f : subset) {
    if (auto H = EstimateTargetHomography(Uv(pairs_[c][f].obs), Points(pairs_[c][f].obs))) Hs.push_back(*H);
  }
  double fu = 0, fv = 0;
  PlanarPoseOptions loose;
  loose.max_rms_px = std::numeric_limits<double>::max();
  bool have_focal =
      FocalFromHomographies(Hs, cu, cv, &fu, &fv) && fu > 0.05 * cam.width && fu < 50.0 * cam.width;
  if (!have_focal) {
    // Sweep: the focal length whose PnP fits the (sub)set of frames best.
    double best = std::numeric_limits<double>::max();
    const std::vector<int> few = Spread(static_cast<int>(subset.size()), 20);
    for (double f = 0.1 * cam.width; f < 20.0 * cam.width; f *= 1.1) {
      model.params = {f, f, cu, cv, 0, 0, 0, 0};
      std::vector<double> rms;
      for (int i : few) {
        const auto& p = pairs_[c][subset[i]];
        auto pose = EstimatePlanarTargetPose(model, Uv(p.obs), Points(p.obs), loose);
        rms.push_back(pose ? pose->rms_px : 1e9);
      }
      const double m = stats::Median(rms);
      if (m < best) {
        best = m;
        fu = fv = f;
      }
    }
    if (!(best < 1e9)) {
      problems->push_back(cam.name + ": focal length initialisation failed (no frame gives a pose)");
      return;
    }
  }
  model.params = {fu, fv, cu, cv, 0, 0, 0, 0};

  // Intrinsics and poses of the subset, robustly: the zero-distortion start can leave tens of
  // pixels at the image edges, so a wide Huber scale first, then the configured one.
  std::vector<int> ok_frames;
  std::vector<std::array<double, 6>> sub_poses;
  for (int f : subset) {
    const auto& p = pairs_[c][f];
    if (auto pose = EstimatePlanarTargetPose(model, Uv(p.obs), Points(p.obs), loose)) {
      ok_frames.push_back(f);
      std::array<double, 6> x;
      ToPose6(pose->cam_from_target, x.data());
      sub_poses.push_back(x);
    }
  }
  if (ok_frames.size() < 3) {
    problems->push_back(cam.name + ": PnP failed on the initial frames");
    return;
  }
  cam_[c].k = model.params;
  for (double scale : {10.0 * opt_.huber_px, opt_.huber_px}) {
    ceres::Problem problem;
    for (size_t k = 0; k < ok_frames.size(); ++k) {
      problem.AddResidualBlock(FrameCost(pairs_[c][ok_frames[k]].obs, /*rig=*/false, scale), nullptr,
                               cam_[c].k.data(), sub_poses[k].data());
    }
    std::vector<double*> poses;
    for (auto& x : sub_poses) poses.push_back(x.data());
    Solve(&problem, poses, {cam_[c].k.data()}, hooks);  // the joint solve refines it
  }
  model.params = cam_[c].k;

  // Every frame with the refined intrinsics. IPPE's pose on the undistorted rays is only the
  // joint solve's start, which optimises every pose: the per-frame refinement on pixels (a Ceres
  // solve per frame) would be done twice.
  PlanarPoseOptions popt;
  popt.min_points = opt_.min_corners_per_frame;
  popt.max_rms_px = opt_.max_pose_rms_px;
  popt.refine = false;
  for (int f : frames) {
    auto& p = pairs_[c][f];
    if (auto pose = EstimatePlanarTargetPose(model, Uv(p.obs), Points(p.obs), popt)) {
      p.pnp_ok = true;
      p.used = true;
      p.cam_from_target = pose->cam_from_target;
    }
  }
}

void Calibrator::InitExtrinsics(int c) {
  std::vector<Rigid3d> candidates;
  for (int f = 0; f < F_; ++f) {
    if (pairs_[0][f].pnp_ok && pairs_[c][f].pnp_ok) {
      candidates.push_back(pairs_[c][f].cam_from_target * pairs_[0][f].cam_from_target.Inverse());
    }
  }
  if (static_cast<int>(candidates.size()) < opt_.min_shared_frames) {
    r_.trust.Fail(in_[c].name + " shares " + std::to_string(candidates.size()) + " usable frames with " +
                  in_[0].name + " (expected at least " + std::to_string(opt_.min_shared_frames) + ")");
    return;
  }
  // Medoid rotation (smallest summed angle to the others) over an evenly spread subset;
  // translation by component-wise median.
  const std::vector<int> sub = Spread(static_cast<int>(candidates.size()), 200);
  double best = std::numeric_limits<double>::max();
  Eigen::Quaterniond q = candidates[sub[0]].rotation;
  for (int i : sub) {
    double sum = 0;
    for (int j : sub) sum += so3::Angle(candidates[i].rotation, candidates[j].rotation);
    if (sum < best) {
      best = sum;
      q = candidates[i].rotation;
    }
  }
  Eigen::Vector3d t;
  for (int k = 0; k < 3; ++k) {
    std::vector<double> v;
    for (int i : sub) v.push_back(candidates[i].translation[k]);
    t[k] = stats::Median(v);
  }
  cam_[c].q = {q.x(), q.y(), q.z(), q.w()};
  cam_[c].t = {t.x(), t.y(), t.z()};
}

bool Calibrator::SolveJoint(double loss_scale) {
  std::vector<camera_ba::Block> blocks;
  for (int f = 0; f < F_; ++f) {
    if (!r_.frame_used[f]) continue;
    for (int c = 0; c < C_; ++c) {
      const Pair& p = pairs_[c][f];
      if (!p.used) continue;
      camera_ba::Block block{c, f, {}};
      for (int i : p.obs) {
        if (r_.obs_inlier[i])
          block.corners.push_back({opt_.model, points_[r_.obs_corner_id[i]], r_.obs_uv.row(i).transpose()});
      }
      if (!block.corners.empty()) blocks.push_back(std::move(block));
    }
  }
  if (blocks.empty()) return false;
  camera_ba::BundleParameters x;
  for (int c = 0; c < C_; ++c) {
    x.intrinsics.push_back(cam_[c].k.data());
    x.rotation.push_back(cam_[c].q.data());
    x.translation.push_back(cam_[c].t.data());
  }
  for (int f = 0; f < F_; ++f) x.poses.push_back(poses_[f].data());
  // Both solves to a 1e-10 relative cost change (BundleOptions). The robust one decides the
  // outliers: near a minimum cost = N sigma^2 / 2 (N residual components), and a cost 1e-6 of it
  // above the minimum leaves the parameters up to sqrt(1e-6 N) ~ 0.8 std away (N ~ 7e5 on
  // imu_april), at a point that depends on the start, and the outliers near the threshold with it
  // (a start from unrefined PnP poses moved the final intrinsics by up to 0.28 std; solved to
  // 1e-10, by 0.009).
  // The least-squares solve starts at the robust optimum, where Gauss-Newton steps are already
  // good, so a wide first trust region takes them undamped (one iteration fewer on imu_april).
  camera_ba::BundleOptions o;
  o.huber_px = loss_scale;
  o.lm.max_iterations = opt_.max_iterations;
  if (loss_scale <= 0) o.lm.initial_trust_region_radius = 1e8;
  const camera_ba::BundleSummary summary =
      camera_ba::SolveBundle(opt_.model, C_, blocks, x, o, hooks_, &timer_.current(), &normal_);
  iterations_ += summary.iterations;
  if (summary.failed) {
    r_.trust.Fail("the joint solve failed: " + summary.message);
    return false;
  }
  return true;
}

ceres::Solver::Summary Calibrator::Solve(ceres::Problem* problem, const std::vector<double*>& poses,
                                         const std::vector<double*>& cameras, const RunHooks& hooks) {
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_SCHUR;
  so.num_threads = 1;  // determinism: Ceres' threaded Schur sums in a thread-dependent order
  so.max_num_iterations = opt_.max_iterations;
  so.logging_type = ceres::SILENT;
  so.function_tolerance = 1e-6;  // the joint solve refines it
  so.gradient_tolerance = 1e-12;
  so.parameter_tolerance = 1e-6;
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (double* p : poses) ordering->AddElementToGroup(p, 0);
  for (double* p : cameras) ordering->AddElementToGroup(p, 1);
  so.linear_solver_ordering.reset(ordering);
  const ceres::Solver::Summary summary = SolveWithHooks(so, problem, hooks, &timer_.current());
  iterations_ += static_cast<int>(summary.iterations.size());
  return summary;
}

void Calibrator::ComputeResiduals() {
  r_.obs_residual.setConstant(std::numeric_limits<double>::quiet_NaN());
  for (int f = 0; f < F_; ++f) {
    if (!r_.frame_used[f]) continue;
    for (int c = 0; c < C_; ++c) {
      if (!pairs_[c][f].used) continue;
      for (int i : pairs_[c][f].obs) {
        const Eigen::Vector3d& X = points_[r_.obs_corner_id[i]];
        const Eigen::Vector2d uv = r_.obs_uv.row(i).transpose();
        double res[2];
        bool ok;
        if (c == 0) {
          ok = TargetReprojectionCost(opt_.model, X, uv)(cam_[0].k.data(), poses_[f].data(), res);
        } else {
          ok = RigTargetReprojectionCost(opt_.model, X, uv)(cam_[c].k.data(), poses_[f].data(),
                                                            cam_[c].q.data(), cam_[c].t.data(), res);
        }
        if (ok) r_.obs_residual.row(i) << res[0], res[1];
      }
    }
  }
}

void Calibrator::OutlierPass() {
  ComputeResiduals();
  for (int c = 0; c < C_; ++c) {
    std::vector<double> norms;
    for (int f = 0; f < F_; ++f) {
      if (!r_.frame_used[f] || !pairs_[c][f].used) continue;
      for (int i : pairs_[c][f].obs) {
        if (r_.obs_residual.row(i).allFinite()) norms.push_back(r_.obs_residual.row(i).norm());
      }
    }
    if (norms.empty()) continue;
    // |r| of a 2-D Gaussian residual is Rayleigh: median = sigma * sqrt(2 ln 2).
    const double sigma = stats::Median(norms) / std::sqrt(2.0 * std::log(2.0));
    const double threshold = std::max(opt_.outlier_sigmas * sigma, opt_.outlier_min_px);
    for (int f = 0; f < F_; ++f) {
      if (!r_.frame_used[f] || !pairs_[c][f].used) continue;
      for (int i : pairs_[c][f].obs) {
        const bool finite = r_.obs_residual.row(i).allFinite();
        r_.obs_inlier[i] = finite && r_.obs_residual.row(i).norm() <= threshold;
      }
      if (NumInliers(pairs_[c][f]) < opt_.min_corners_per_frame) pairs_[c][f].used = false;
    }
  }
  for (int f = 0; f < F_; ++f) {
    bool any = false;
    for (int c = 0; c < C_; ++c) any = any || pairs_[c][f].used;
    r_.frame_used[f] = any;
  }
}

void Calibrator::Covariance() {
  // J^T J of the least-squares solve at its solution (its loss is the plain squared one, so these
  // are the Gauss-Newton information's blocks), the poses eliminated frame by frame.
  const camera_ba::NormalEquations& ne = normal_;
  const int G = kNumCameraParams * C_ + 6 * (C_ - 1);
  Eigen::MatrixXd U = ne.U;
  const double ssr = 2.0 * ne.cost;
  const long long num_res = ne.num_residuals;
  const int num_frames = static_cast<int>(ne.frames.size());
  frame_blocks_.clear();
  for (int k = 0; k < num_frames; ++k) {
    const auto& pose = poses_[ne.frames[k]];
    const Eigen::Matrix<double, 6, 6> V = ne.V.middleCols<6>(6 * k);
    const auto W = ne.W.middleCols<6>(6 * k);
    FrameBlock b;
    ceres::AngleAxisToRotationMatrix(pose.data(), ceres::ColumnMajorAdapter3x3(b.R.data()));
    b.Jr = so3::RightJacobian(Eigen::Vector3d(pose[0], pose[1], pose[2]));
    b.t = Eigen::Vector3d(pose[3], pose[4], pose[5]);
    b.V_inv = camera_calibration_internal::LdltInverse(V);
    b.W_V_inv = W * b.V_inv;
    U -= b.W_V_inv * W.transpose();
    frame_blocks_.push_back(std::move(b));
  }
  const long long dof = num_res - G - 6LL * num_frames;
  if (dof <= 0) {
    r_.trust.Fail("fewer residuals than unknowns: the calibration is not determined");
    r_.covariance = Eigen::MatrixXd::Constant(G, G, std::numeric_limits<double>::quiet_NaN());
    return;
  }
  const double sigma2 = ssr / static_cast<double>(dof);
  r_.residual_sigma_px = std::sqrt(sigma2);
  const Eigen::VectorXd d = U.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd scaled = d.asDiagonal() * U * d.asDiagonal();
  const Eigen::VectorXd ev = camera_calibration_internal::SymmetricEigenvalues(scaled);
  r_.scaled_rcond = ev(ev.size() - 1) > 0 ? std::max(ev(0), 0.0) / ev(ev.size() - 1) : 0.0;
  if (!(r_.scaled_rcond >= opt_.min_scaled_rcond)) {
    std::ostringstream s;
    s << "near-singular covariance (scaled reciprocal condition " << r_.scaled_rcond << " < "
      << opt_.min_scaled_rcond << "): the views do not determine all parameters";
    r_.trust.Fail(s.str());
  }
  // Invert in the scaled space (better conditioned), then unscale.
  const Eigen::MatrixXd inv_scaled = camera_calibration_internal::LdltInverse(scaled);
  r_.covariance = sigma2 * (d.asDiagonal() * inv_scaled * d.asDiagonal());
}

void Calibrator::Stats() {
  for (int c = 0; c < C_; ++c) {
    auto& s = r_.cameras[c].stats;
    double sum_sq = 0.0;
    const int g = opt_.coverage_grid;
    std::vector<char> cells(g * g, 0);
    for (int f = 0; f < F_; ++f) {
      const Pair& p = pairs_[c][f];
      if (p.obs.empty()) continue;
      const bool used = r_.frame_used[f] && p.used;
      if (used)
        ++s.frames_used;
      else
        ++s.frames_rejected;
      for (int i : p.obs) {
        if (used && r_.obs_inlier[i] && r_.obs_residual.row(i).allFinite()) {
          ++s.corners_used;
          sum_sq += r_.obs_residual.row(i).squaredNorm();
          const int cx = std::clamp(static_cast<int>(r_.obs_uv(i, 0) / in_[c].width * g), 0, g - 1);
          const int cy = std::clamp(static_cast<int>(r_.obs_uv(i, 1) / in_[c].height * g), 0, g - 1);
          cells[cy * g + cx] = 1;
        } else {
          ++s.corners_rejected;
        }
      }
    }
    s.reprojection_rms_px = s.corners_used > 0 ? std::sqrt(sum_sq / s.corners_used) : 0.0;
    s.coverage = static_cast<double>(std::count(cells.begin(), cells.end(), 1)) / (g * g);
    for (int k = 0; k < kNumCameraParams; ++k) {
      s.intrinsics_std[k] =
          r_.covariance.rows() > 0
              ? std::sqrt(std::max(0.0, r_.covariance(kNumCameraParams * c + k, kNumCameraParams * c + k)))
              : std::numeric_limits<double>::quiet_NaN();
    }
    const std::string& name = in_[c].name;
    if (s.frames_used < opt_.min_frames) {
      r_.trust.Fail(name + ": " + std::to_string(s.frames_used) + " frames used (expected at least " +
                    std::to_string(opt_.min_frames) + ")");
    }
    if (s.coverage < opt_.min_coverage) {
      std::ostringstream m;
      m << name << ": poor coverage of the image: corners in " << std::round(100 * s.coverage) << "% of a "
        << g << "x" << g << " grid (expected at least " << std::round(100 * opt_.min_coverage) << "%)";
      r_.trust.Fail(m.str());
    }
    const double rel = s.intrinsics_std[0] / cam_[c].k[0];
    if (!(rel <= opt_.max_relative_focal_std)) {
      std::ostringstream m;
      m << name << ": focal length uncertain (std(fu)/fu = " << rel << ", expected at most "
        << opt_.max_relative_focal_std << ")";
      r_.trust.Fail(m.str());
    }
  }
  for (int c = 0; c < C_; ++c) {
    CalibratedCamera& cam = r_.cameras[c];
    cam.rotation_std.setZero();
    cam.translation_std.setZero();
    if (c == 0 || r_.covariance.rows() == 0) continue;
    const int e = kNumCameraParams * C_ + 6 * (c - 1);
    for (int k = 0; k < 3; ++k) {
      cam.rotation_std[k] = std::sqrt(std::max(0.0, r_.covariance(e + k, e + k)));
      cam.translation_std[k] = std::sqrt(std::max(0.0, r_.covariance(e + 3 + k, e + 3 + k)));
    }
  }
}

double Calibrator::MedianTargetDistance(int c) const {
  // Distance from camera c to the centroid of the inlier corners of each frame it used.
  const Rigid3d cam_from_cam0 = CamFromCam0(c);
  std::vector<double> d;
  for (int f = 0; f < F_; ++f) {
    const Pair& p = pairs_[c][f];
    if (!r_.frame_used[f] || !p.used) continue;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    int n = 0;
    for (int i : p.obs) {
      if (!r_.obs_inlier[i]) continue;
      sum += points_[r_.obs_corner_id[i]];
      ++n;
    }
    if (n > 0) d.push_back((cam_from_cam0 * (FromPose6(poses_[f].data()) * (sum / n))).norm());
  }
  return stats::Median(d);
}

void Calibrator::ProjectionUncertaintyMap(int c, double distance, ProjectionUncertainty* out,
                                          bool intrinsics_only) {
  ProjectionUncertainty& u = *out;
  const int G = static_cast<int>(r_.covariance.rows());
  if (G == 0 || frame_blocks_.empty() || !r_.covariance.allFinite() || !(distance > 0)) return;
  u.distance_m = distance;
  // Infinity as a limit: far enough that the translations' share is below 1e-6 of the rotations'.
  const double d = std::isfinite(distance) ? distance : 1e6 * std::max(1.0, MedianTargetDistance(c));
  if (!std::isfinite(d)) return;
  CameraModel model;
  model.type = opt_.model;
  model.width = in_[c].width;
  model.height = in_[c].height;
  model.params = cam_[c].k;
  const int nu = opt_.uncertainty_grid_width;
  const int nv =
      std::max(2, static_cast<int>(std::lround(static_cast<double>(model.height) / model.width * nu)));
  u.grid_u = Eigen::VectorXd::LinSpaced(nu, 0.0, model.width - 1.0);
  u.grid_v = Eigen::VectorXd::LinSpaced(nv, 0.0, model.height - 1.0);
  u.std_px.setConstant(nv, nu, std::numeric_limits<double>::quiet_NaN());
  const Rigid3d cam_from_cam0 = CamFromCam0(c);
  const Eigen::Matrix3d R_c = cam_from_cam0.rotation.toRotationMatrix();
  const int k_index = kNumCameraParams * c;
  const int e_index = kNumCameraParams * C_ + 6 * (c - 1);
  const double inv_F = 1.0 / static_cast<double>(frame_blocks_.size());
  const double sigma2 = r_.residual_sigma_px * r_.residual_sigma_px;
  const FrameSums sums = SumFrameBlocks(G);
  std::vector<double> finite;
  for (int i = 0; i < nv; ++i) {
    for (int j = 0; j < nu; ++j) {
      Eigen::Vector3d ray;
      if (!model.Unproject(Eigen::Vector2d(u.grid_u[j], u.grid_v[i]), &ray)) continue;
      const Eigen::Vector3d p_c = d * ray.normalized();
      const Eigen::Vector3d p_0 = cam_from_cam0.Inverse() * p_c;
      double uv[2];
      Eigen::Matrix<double, 2, 8, Eigen::RowMajor> J_k;
      Eigen::Matrix<double, 2, 3> J_P;
      if (!reprojection_internal::ProjectWithJacobians(opt_.model, cam_[c].k.data(), p_c, uv, J_k.data(),
                                                       &J_P)) {
        continue;
      }
      if (intrinsics_only) {
        // Var(q) = J_k Sigma_KK J_k^T (step 6): the marginal covariance of K_c, nothing tied.
        const Eigen::Matrix2d var =
            J_k * r_.covariance.block<kNumCameraParams, kNumCameraParams>(k_index, k_index) * J_k.transpose();
        const double s = std::sqrt(std::max(0.0, var.trace()));
        u.std_px(i, j) = s;
        finite.push_back(s);
        continue;
      }
      // Globals: the intrinsics and, for c > 0, the left rotation vector (d(Exp(phi) R p)/d phi =
      // -[R p]x) and translation of cam_from_cam0.
      Eigen::Matrix<double, 2, Eigen::Dynamic> J_g = Eigen::Matrix<double, 2, Eigen::Dynamic>::Zero(2, G);
      J_g.middleCols<8>(k_index) = J_k;
      if (c > 0) {
        J_g.middleCols<3>(e_index) = -J_P * so3::Hat<double>(Eigen::Vector3d(R_c * p_0));
        J_g.middleCols<3>(e_index + 3) = J_P;
      }
      // Each frame's share of the mean point: dq/d pose_f = (1/F) (J_P R_c) [-R_f [x_f]x J_r, I]
      // with x_f = R_f^T (p_0 - t_f), and R_f [x_f]x = [p_0 - t_f]x R_f.
      // Summed over the frames with the per-point factors taken out (see FrameSums):
      // sum_f A_f W_f^T = M (QWtWb - H PWt), sum_f A_f V_f A_f^T = M S M^T with H = [p_0]x.
      const Eigen::Matrix<double, 2, 3> M = inv_F * J_P * R_c;
      const Eigen::Matrix3d H = so3::Hat<double>(p_0);
      const Eigen::Matrix<double, 2, Eigen::Dynamic> B = M * (sums.QWtWb - H * sums.PWt);
      const Eigen::Matrix3d XV12 = sums.QV12 - H * sums.PV12;
      const Eigen::Matrix3d S = sums.QVQ - sums.PVQ.transpose() * H.transpose() - H * sums.PVQ +
                                H * sums.PVP * H.transpose() + XV12 + XV12.transpose() + sums.V22;
      const Eigen::Matrix2d frame_var = M * S * M.transpose();
      const Eigen::Matrix<double, 2, Eigen::Dynamic> D = J_g - B;
      const Eigen::Matrix2d var = D * r_.covariance * D.transpose() + sigma2 * frame_var;
      const double s = std::sqrt(std::max(0.0, var.trace()));
      u.std_px(i, j) = s;
      finite.push_back(s);
    }
    hooks_.CheckInterrupt();
  }
  if (finite.empty()) return;
  u.median_px = stats::Median(finite);
  u.p95_px = stats::Percentile(finite, 95.0);
  u.max_px = *std::max_element(finite.begin(), finite.end());
}

CameraCalibrationResult Calibrator::Run() {
  const auto start = Clock::now();
  timer_.Begin("index");
  opt_.Check();
  Index();
  r_.cameras.assign(C_, {});
  for (int c = 0; c < C_; ++c) r_.cameras[c].name = in_[c].name;
  cam_.assign(C_, CamParams());
  poses_.assign(F_, {});
  r_.frame_used.assign(F_, false);
  auto finish = [&]() {
    for (int c = 0; c < C_; ++c) {
      CalibratedCamera& cam = r_.cameras[c];
      cam.model.type = opt_.model;
      cam.model.width = in_[c].width;
      cam.model.height = in_[c].height;
      cam.model.params = cam_[c].k;
      cam.cam_from_cam0 = CamFromCam0(c);
    }
    r_.cam0_from_target.clear();
    for (int f = 0; f < F_; ++f) r_.cam0_from_target.push_back(FromPose6(poses_[f].data()));
    r_.solver_iterations = iterations_;
    r_.solve_seconds = std::chrono::duration<double>(Clock::now() - start).count();
    r_.stage_seconds = timer_.Finish();
    return std::move(r_);
  };

  timer_.Begin("camera initialisation");
  InitCameras();
  if (!r_.trust.usable()) return finish();
  timer_.Begin("extrinsics initialisation");
  for (int c = 1; c < C_; ++c) InitExtrinsics(c);
  if (!r_.trust.usable()) return finish();

  // Target pose of each frame in cam0: from cam0's PnP when it saw the frame, else through
  // the first camera that did.
  for (int f = 0; f < F_; ++f) {
    for (int c = 0; c < C_; ++c) {
      if (!pairs_[c][f].pnp_ok) continue;
      ToPose6(CamFromCam0(c).Inverse() * pairs_[c][f].cam_from_target, poses_[f].data());
      r_.frame_used[f] = true;
      break;
    }
  }
  timer_.Begin("robust joint solve");
  if (!SolveJoint(opt_.huber_px)) return finish();
  timer_.Begin("least-squares joint solve");
  OutlierPass();
  if (!SolveJoint(0.0)) return finish();
  timer_.Begin("covariance and statistics");
  ComputeResiduals();
  Covariance();
  Stats();
  timer_.Begin("projection uncertainty");
  for (int c = 0; c < C_; ++c) {
    ProjectionUncertaintyMap(c, MedianTargetDistance(c), &r_.cameras[c].projection_uncertainty);
    ProjectionUncertaintyMap(c, std::numeric_limits<double>::infinity(),
                             &r_.cameras[c].projection_uncertainty_infinity);
    ProjectionUncertaintyMap(c, std::numeric_limits<double>::infinity(),
                             &r_.cameras[c].projection_uncertainty_intrinsics_only, /*intrinsics_only=*/true);
  }
  return finish();
}

}  // namespace

CameraCalibrationResult CalibrateCameras(const std::vector<CameraObservations>& cameras,
                                         const std::vector<Eigen::Vector3d>& target_points,
                                         const CameraCalibrationOptions& options, const RunHooks& hooks) {
  return Calibrator(cameras, target_points, options, hooks).Run();
}

}  // namespace eurocalib::solvers
