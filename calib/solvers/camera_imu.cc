#include "calib/solvers/camera_imu.h"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "calib/core/constants.h"
#include "calib/core/statistics.h"
#include "calib/imu/imu_noise.h"
#include "calib/solvers/camera_imu_internal.h"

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

namespace camera_imu_internal {

using stats::Median;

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

}  // namespace camera_imu_internal

using camera_imu_internal::Solver;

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
