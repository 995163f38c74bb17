// Projection difference between two camera models over the imager (mrcal's way of comparing
// calibrations, data_specs/compare_report.md).
//
// For every point q of a regular grid over model a's imager, the ray v = unproject_a(q) is
// projected by model b; the difference is |project_b(R v) - q| in pixels.
//   intrinsics only: R = I. Shows every change, including a principal-point shift.
//   fitted:          R = argmin_R sum_q |project_b(R v_q) - q|^2, the rotation implied by the two
//                    intrinsics for points at infinity (mrcal's implied_Rt10 at infinity; mrcal
//                    minimises an angle-based Huber cost inside a focus region, here the pixel
//                    residuals over the whole imager are least-squared). A principal-point shift
//                    is mostly absorbed by R, so report both.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "calib/camera/camera_model.h"

namespace eurocalib::eval {

struct ProjectionDiffOptions {
  int grid_width = 60;        // grid points across; rows round(height / width * grid_width) (mrcal)
  bool fit_rotation = false;  // false: intrinsics only; true: fit the implied rotation
  int max_iterations = 100;   // of the rotation fit
  void Check() const;         // throws std::invalid_argument
};

struct ProjectionDiffResult {
  // Grid points: u along columns (0 .. width-1), v along rows (0 .. height-1), px.
  Eigen::VectorXd grid_u;
  Eigen::VectorXd grid_v;
  // diff_px(row, col) = difference at (grid_u[col], grid_v[row]); NaN where a cannot unproject
  // or b cannot project (outside a model's valid range).
  Eigen::MatrixXd diff_px;
  Eigen::Quaterniond b_from_a = Eigen::Quaterniond::Identity();  // fitted rotation (I if none)
  int num_valid = 0;
  int num_points = 0;
  // Over the valid points; percentiles interpolate linearly (numpy's default, calib/core/statistics.h).
  double median_px = 0.0;
  double p95_px = 0.0;
  double max_px = 0.0;
  double rms_px = 0.0;
  double fitted_rotation = 0.0;  // angle of b_from_a, rad
};

// Throws std::invalid_argument for bad options or models without a resolution, and
// std::runtime_error when fewer than 3 grid points are valid.
ProjectionDiffResult ProjectionDifference(const CameraModel& a, const CameraModel& b,
                                          const ProjectionDiffOptions& options = {});

}  // namespace eurocalib::eval
