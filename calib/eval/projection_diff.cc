#include "calib/eval/projection_diff.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <ceres/ceres.h>

#include "calib/core/manifolds.h"
#include "calib/core/so3.h"
#include "calib/core/statistics.h"

namespace eurocalib::eval {
namespace {

// r = project_b(R * ray) - q_observed, R a unit quaternion (Eigen storage x y z w) on the
// left-perturbation manifold of calib/core/manifolds.h.
struct RotatedProjectionResidual {
  RotatedProjectionResidual(const CameraModel& b, const Eigen::Vector3d& ray, const Eigen::Vector2d& q)
      : b_(b), ray_(ray), q_(q) {}

  template <typename T>
  bool operator()(const T* const b_from_a, T* residual) const {
    const Eigen::Matrix<T, 3, 1> rotated = Eigen::Map<const Eigen::Quaternion<T>>(b_from_a) * ray_.cast<T>();
    T params[kNumCameraParams];
    for (int i = 0; i < kNumCameraParams; ++i) params[i] = T(b_.params[i]);
    T uv[2];
    if (!ProjectPoint(b_.type, params, rotated.data(), uv)) return false;
    residual[0] = uv[0] - T(q_.x());
    residual[1] = uv[1] - T(q_.y());
    return true;
  }

  static ceres::CostFunction* Create(const CameraModel& b, const Eigen::Vector3d& ray,
                                     const Eigen::Vector2d& q) {
    return new ceres::AutoDiffCostFunction<RotatedProjectionResidual, 2, 4>(
        new RotatedProjectionResidual(b, ray, q));
  }

  const CameraModel& b_;
  Eigen::Vector3d ray_;
  Eigen::Vector2d q_;
};

void CheckModel(const CameraModel& m, const char* which) {
  if (m.width <= 1 || m.height <= 1) {
    throw std::invalid_argument(std::string("projection difference: model ") + which +
                                " has no resolution (width and height must be > 1)");
  }
  if (!(m.params[0] > 0 && m.params[1] > 0)) {
    throw std::invalid_argument(std::string("projection difference: model ") + which +
                                " has non-positive focal lengths");
  }
  for (double p : m.params) {
    if (!std::isfinite(p)) {
      throw std::invalid_argument(std::string("projection difference: model ") + which +
                                  " has a non-finite parameter");
    }
  }
}

}  // namespace

void ProjectionDiffOptions::Check() const {
  if (grid_width < 2 || grid_width > 2000) {
    throw std::invalid_argument("ProjectionDiffOptions.grid_width must be in [2, 2000], got " +
                                std::to_string(grid_width));
  }
  if (max_iterations < 1) throw std::invalid_argument("ProjectionDiffOptions.max_iterations must be >= 1");
}

ProjectionDiffResult ProjectionDifference(const CameraModel& a, const CameraModel& b,
                                          const ProjectionDiffOptions& options) {
  options.Check();
  CheckModel(a, "a");
  CheckModel(b, "b");
  // Grid like mrcal.sample_imager: gridn_width across, rows in proportion, ends on the edges.
  const int nu = options.grid_width;
  const int nv = std::max(
      2, static_cast<int>(std::lround(static_cast<double>(a.height) / static_cast<double>(a.width) * nu)));
  ProjectionDiffResult r;
  r.grid_u = Eigen::VectorXd::LinSpaced(nu, 0.0, a.width - 1.0);
  r.grid_v = Eigen::VectorXd::LinSpaced(nv, 0.0, a.height - 1.0);
  r.num_points = nu * nv;

  // Unit rays of a, and which grid points unproject.
  std::vector<Eigen::Vector3d> rays(r.num_points);
  std::vector<char> ok(r.num_points, 0);
  for (int i = 0; i < nv; ++i) {
    for (int j = 0; j < nu; ++j) {
      Eigen::Vector3d ray;
      if (a.Unproject(Eigen::Vector2d(r.grid_u[j], r.grid_v[i]), &ray)) {
        rays[i * nu + j] = ray.normalized();
        ok[i * nu + j] = 1;
      }
    }
  }

  Eigen::Quaterniond b_from_a = Eigen::Quaterniond::Identity();
  if (options.fit_rotation) {
    double quat_xyzw[4] = {0.0, 0.0, 0.0, 1.0};
    ceres::Problem problem;
    int n_res = 0;
    for (int k = 0; k < r.num_points; ++k) {
      if (!ok[k]) continue;
      Eigen::Vector2d uv;
      if (!b.Project(rays[k], &uv)) continue;  // outside b at the start: leave out of the fit
      const Eigen::Vector2d q(r.grid_u[k % nu], r.grid_v[k / nu]);
      problem.AddResidualBlock(RotatedProjectionResidual::Create(b, rays[k], q), nullptr, quat_xyzw);
      ++n_res;
    }
    if (n_res < 3)
      throw std::runtime_error("projection difference: fewer than 3 grid points project in both models");
    problem.SetManifold(quat_xyzw, NewRotationManifold());
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = options.max_iterations;
    so.function_tolerance = 1e-15;
    so.gradient_tolerance = 1e-15;
    so.parameter_tolerance = 1e-14;
    so.num_threads = 1;  // deterministic summation order
    so.logging_type = ceres::SILENT;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
    if (!summary.IsSolutionUsable()) {
      throw std::runtime_error("projection difference: rotation fit failed: " + summary.message);
    }
    b_from_a = Eigen::Quaterniond(quat_xyzw[3], quat_xyzw[0], quat_xyzw[1], quat_xyzw[2]).normalized();
  }

  r.diff_px = Eigen::MatrixXd::Constant(nv, nu, std::numeric_limits<double>::quiet_NaN());
  std::vector<double> valid;
  valid.reserve(r.num_points);
  double sum_sq = 0.0;
  for (int k = 0; k < r.num_points; ++k) {
    if (!ok[k]) continue;
    Eigen::Vector2d uv;
    if (!b.Project(b_from_a * rays[k], &uv)) continue;
    const double d = (uv - Eigen::Vector2d(r.grid_u[k % nu], r.grid_v[k / nu])).norm();
    r.diff_px(k / nu, k % nu) = d;
    valid.push_back(d);
    sum_sq += d * d;
  }
  r.num_valid = static_cast<int>(valid.size());
  if (r.num_valid < 3)
    throw std::runtime_error("projection difference: fewer than 3 grid points project in both models");
  r.median_px = stats::Median(valid);
  r.p95_px = stats::Percentile(valid, 95.0);
  r.max_px = *std::max_element(valid.begin(), valid.end());
  r.rms_px = std::sqrt(sum_sq / r.num_valid);
  r.b_from_a = b_from_a;
  r.fitted_rotation = so3::Angle(b_from_a);
  return r;
}

}  // namespace eurocalib::eval
