// The camera-IMU solver's solve rounds and the solution's residuals, IMU predictions and
// excitation (camera_imu_internal.h).
#include <algorithm>
#include <cmath>
#include <vector>

#include <ceres/ceres.h>

#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/solvers/camera_imu_internal.h"

namespace eurocalib::solvers::camera_imu_internal {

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
    // The trajectory solve (extrinsics held) only provides the full solve's starting point,
    // which converges to 1e-10 on its own: stopping it at a 1e-3 relative cost change skips its
    // last iterations (on imu_april, each < 0.2% of the cost) and leaves the
    // solution unchanged.
    o.function_tolerance = refine_extrinsics ? 1e-10 : 1e-3;
    o.gradient_tolerance = 1e-12;
    // Both solves start near their minimum (the trajectory from the initialisation, the full
    // solve from the trajectory), where the Gauss-Newton step is good: Ceres' default first
    // radius (1e4) damped those steps, and LM took several iterations to widen it. With 1e8, on
    // imu_april the trajectory solve takes 4 iterations instead of 7 and the full solve 4 instead
    // of 11, to the same final cost (to 1e-15) and T_BS (within 3e-5 of its std); a step that
    // fails still shrinks the radius as before.
    o.initial_trust_region_radius = 1e8;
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

// The members the solver's other files call.
template ceres::Solver::Summary Solver<4>::Solve(bool);
template void Solver<4>::Finish();
template ceres::Solver::Summary Solver<6>::Solve(bool);
template void Solver<6>::Finish();

}  // namespace eurocalib::solvers::camera_imu_internal
