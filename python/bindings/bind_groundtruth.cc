// align-groundtruth: the batch ground-truth alignment (calib/solvers/groundtruth_alignment.h).
#include <memory>

#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/solvers/groundtruth_alignment.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using solvers::GroundTruthOptions;
using solvers::GroundTruthResult;

solvers::ImuSamples MakeImu(const I64Array& t, const Eigen::MatrixXd& values) {
  if (values.cols() != 6 || values.rows() != t.size()) {
    throw std::invalid_argument("IMU values must be N x 6 (gyro xyz, accel xyz) with N stamps");
  }
  solvers::ImuSamples imu;
  imu.t_ns = FromArray<std::int64_t>(t);
  imu.gyro = values.leftCols(3);
  imu.accel = values.rightCols(3);
  return imu;
}

solvers::TrackerSamples MakeTracker(const I64Array& t, const Eigen::MatrixXd& values) {
  if ((values.cols() != 3 && values.cols() != 7) || values.rows() != t.size()) {
    throw std::invalid_argument(
        "tracker values must be N x 7 (p xyz, q wxyz) or N x 3 (p xyz) with N stamps");
  }
  solvers::TrackerSamples tr;
  tr.t_ns = FromArray<std::int64_t>(t);
  tr.position = values.leftCols(3);
  if (values.cols() == 7) tr.orientation_wxyz = values.rightCols(4);
  return tr;
}

solvers::OffsetModel ParseOffsetModel(const std::string& name) {
  if (name == "constant") return solvers::OffsetModel::kConstant;
  if (name == "linear") return solvers::OffsetModel::kLinear;
  if (name == "piecewise-linear") return solvers::OffsetModel::kPiecewiseLinear;
  throw std::invalid_argument("offset_model " + name + " (expected constant, linear or piecewise-linear)");
}

const char* OffsetModelName(solvers::OffsetModel m) {
  switch (m) {
    case solvers::OffsetModel::kConstant:
      return "constant";
    case solvers::OffsetModel::kLinear:
      return "linear";
    case solvers::OffsetModel::kPiecewiseLinear:
      return "piecewise-linear";
  }
  return "";
}

py::dict ImuModelDict(const GroundTruthResult& r) {
  const solvers::ImuModelSelection& s = r.imu_model_selection;
  py::object none = py::none();
  py::dict selection(py::arg("statistic") = s.tested ? py::cast(s.statistic) : none,
                     py::arg("statistic_robust") = s.tested ? py::cast(s.statistic_robust) : none,
                     py::arg("dof") = s.tested ? py::cast(s.dof) : none,
                     py::arg("p_value") = s.tested ? py::cast(s.p_value) : none,
                     py::arg("rejected") = s.rejected, py::arg("skipped") = s.skipped,
                     py::arg("reason") = s.reason);
  return py::dict(py::arg("model") = ImuModelName(r.imu_model), py::arg("selection") = selection,
                  py::arg("gyro_matrix") = r.gyro_matrix, py::arg("accel_matrix") = r.accel_matrix,
                  py::arg("gyro_matrix_std") = r.gyro_matrix_std,
                  py::arg("accel_matrix_std") = r.accel_matrix_std,
                  py::arg("gyro_matrix_std_white") = r.gyro_matrix_std_white,
                  py::arg("accel_matrix_std_white") = r.accel_matrix_std_white);
}

py::dict StatsDict(const solvers::ResidualStats& s) {
  return py::dict(py::arg("count") = s.count, py::arg("rms") = s.rms, py::arg("p50") = s.p50,
                  py::arg("p95") = s.p95, py::arg("max") = s.max);
}

py::dict SearchDict(const solvers::OffsetSearch& s) {
  return py::dict(py::arg("coarse_lag_s") = s.coarse_lag_s, py::arg("coarse_score") = s.coarse_score,
                  py::arg("fine_lag_s") = s.fine_lag_s, py::arg("fine_score") = s.fine_score,
                  py::arg("best_lag_s") = s.best_lag_s, py::arg("best_score") = s.best_score,
                  py::arg("second_peak_score") = s.second_peak_score);
}

py::dict CleaningDict(const solvers::TrackerCleaning& c) {
  return py::dict(
      py::arg("num_input") = c.num_input, py::arg("num_non_increasing") = c.num_non_increasing,
      py::arg("num_jump_outliers") = c.num_jump_outliers,
      py::arg("num_residual_outliers") = c.num_residual_outliers,
      py::arg("num_outside_imu") = c.num_outside_imu, py::arg("num_used") = c.num_used,
      py::arg("num_dropouts") = c.num_dropouts, py::arg("dropout_total_s") = c.dropout_total_s,
      py::arg("longest_dropout_s") = c.longest_dropout_s, py::arg("num_irregular") = c.num_irregular,
      py::arg("nominal_period_s") = c.nominal_period_s, py::arg("stamp_jitter_s") = c.stamp_jitter_s);
}

py::list SegmentsList(const std::vector<solvers::ImuSegment>& segments) {
  py::list out;
  for (const solvers::ImuSegment& g : segments) {
    out.append(py::dict(py::arg("first_ns") = g.first_ns, py::arg("last_ns") = g.last_ns,
                        py::arg("num_samples") = g.num_samples, py::arg("used") = g.used));
  }
  return out;
}

py::dict FitDict(const solvers::FitCheck& f) {
  return py::dict(
      py::arg("tracker_position_rms_per_axis_m") = f.tracker_position_rms_per_axis_m,
      py::arg("tracker_rotation_rms_per_axis_rad") = f.tracker_rotation_rms_per_axis_rad,
      py::arg("tracker_position_whitened_rms") = f.tracker_position_whitened_rms,
      py::arg("tracker_rotation_whitened_rms") = f.tracker_rotation_whitened_rms,
      py::arg("outlier_fraction") = f.outlier_fraction, py::arg("gyro_chi2_per_n") = f.gyro_chi2_per_n,
      py::arg("accel_chi2_per_n") = f.accel_chi2_per_n, py::arg("bias_chi2_per_n") = f.bias_chi2_per_n);
}

py::dict LimitsDict(const GroundTruthOptions& o) {
  return py::dict(py::arg("tracker_position_sigma_m") = o.tracker_position_sigma_m,
                  py::arg("tracker_rotation_sigma_rad") = o.tracker_rotation_sigma_rad,
                  py::arg("max_tracker_noise_ratio") = o.max_tracker_noise_ratio,
                  py::arg("max_tracker_whitened_rms") = o.max_tracker_whitened_rms,
                  py::arg("max_outlier_fraction") = o.max_outlier_fraction,
                  py::arg("max_imu_chi2_per_n") = o.max_imu_chi2_per_n,
                  py::arg("min_segment_s") = o.min_segment_s);
}

// The result as the dict eurocalib.groundtruth turns into an AlignmentResult (SI units).
py::dict ResultDict(const GroundTruthResult& r, const GroundTruthOptions& o) {
  Eigen::MatrixXd gt(r.state_t_ns.size(), 16);
  gt << r.p_RB, r.q_RB_wxyz, r.v_RB, r.gyro_bias, r.accel_bias;
  const Eigen::Quaterniond& q = r.initial_rotation_BS;
  py::dict residuals(py::arg("imu_rotation_whitened") = StatsDict(r.imu_rotation_whitened),
                     py::arg("imu_position_velocity_whitened") = StatsDict(r.imu_position_velocity_whitened),
                     py::arg("imu_bias_whitened") = StatsDict(r.imu_bias_whitened),
                     py::arg("tracker_position_m") = StatsDict(r.tracker_position_m),
                     py::arg("tracker_rotation_rad") = StatsDict(r.tracker_rotation_rad));
  py::dict offset(py::arg("model") = OffsetModelName(r.offset_model),
                  py::arg("reference_ns") = r.offset_reference_ns,
                  py::arg("knot_spacing_s") = r.knot_spacing_s, py::arg("params") = r.offset_params,
                  py::arg("cov") = r.offset_cov, py::arg("cov_white") = r.offset_cov_white);
  py::dict correlation(py::arg("bandwidth_s") = r.covariance_bandwidth_s,
                       py::arg("imu") = r.imu_residual_autocorrelation,
                       py::arg("tracker_position") = r.tracker_position_residual_autocorrelation,
                       py::arg("tracker_rotation") = r.tracker_rotation_residual_autocorrelation);
  py::dict solver(py::arg("iterations") = r.num_iterations, py::arg("final_cost") = r.final_cost,
                  py::arg("converged") = r.converged, py::arg("core_time_s") = r.solve_time_s,
                  py::arg("stage_seconds") = r.stage_seconds);
  return py::dict(
      py::arg("T_BS") = r.body_from_sensor.ToMatrix(),
      py::arg("T_BS_covariance") = Eigen::MatrixXd(r.body_from_sensor_covariance),
      py::arg("T_BS_covariance_white") = Eigen::MatrixXd(r.body_from_sensor_covariance_white),
      py::arg("residual_correlation") = correlation,
      py::arg("gravity_in_tracker") = Eigen::Vector3d(r.gravity_in_tracker),
      py::arg("gravity_direction_std_rad") = r.gravity_direction_std_rad,
      py::arg("gravity_direction_std_white_rad") = r.gravity_direction_std_white_rad,
      py::arg("offset") = offset, py::arg("state_t_ns") = ToArray(r.state_t_ns), py::arg("groundtruth") = gt,
      py::arg("search") = SearchDict(r.search),
      py::arg("initial_rotation_BS_wxyz") = Eigen::Vector4d(q.w(), q.x(), q.y(), q.z()),
      py::arg("initial_gyro_bias") = Eigen::Vector3d(r.initial_gyro_bias),
      py::arg("angular_rate_rms_rad_s") = r.angular_rate_rms_rad_s, py::arg("residuals") = residuals,
      py::arg("tracker_position_sigma_m") = r.tracker_position_sigma_m,
      py::arg("tracker_rotation_sigma_rad") = r.tracker_rotation_sigma_rad,
      py::arg("residual_t_ns") = ToArray(r.residual_t_ns),
      py::arg("residual_position_m") = r.residual_position_m,
      py::arg("residual_rotation_rad") = r.residual_rotation_rad,
      py::arg("cleaning") = CleaningDict(r.cleaning), py::arg("segments") = SegmentsList(r.segments),
      py::arg("fit") = FitDict(r.fit), py::arg("fit_limits") = LimitsDict(o), py::arg("solver") = solver,
      py::arg("imu_model") = ImuModelDict(r), py::arg("problems") = r.trust.problems,
      py::arg("warnings") = r.trust.warnings, py::arg("brief") = r.BriefReport());
}

// RunHooks for a solve without the GIL: Ctrl-C through Python's signal handlers, progress to a
// Python callable (with the GIL). An exception raised by the callable stops the solve and is
// re-raised once the solver has returned (see Rethrow).
struct PythonHooks {
  explicit PythonHooks(py::object progress_callable) : progress_fn(std::move(progress_callable)) {
    hooks.interrupted = [this] { return callback_error != nullptr || InterruptRequested(); };
    if (progress_fn.is_none()) return;
    hooks.progress = [this](const solvers::Progress& p) {
      py::gil_scoped_acquire gil;
      if (callback_error) return;
      try {
        progress_fn(py::dict(py::arg("stage") = p.stage, py::arg("stage_index") = p.stage_index,
                             py::arg("num_stages") = p.num_stages, py::arg("iteration") = p.iteration,
                             py::arg("max_iterations") = p.max_iterations, py::arg("cost") = p.cost));
      } catch (py::error_already_set& e) {
        callback_error = std::make_unique<py::error_already_set>(std::move(e));
      }
    };
  }
  // With the GIL: the callable's exception, if it raised one.
  void Rethrow() {
    if (callback_error) {
      std::unique_ptr<py::error_already_set> e = std::move(callback_error);
      throw std::move(*e);
    }
  }
  ~PythonHooks() {
    if (callback_error) {
      py::gil_scoped_acquire gil;
      callback_error.reset();
    }
  }
  py::object progress_fn;
  std::unique_ptr<py::error_already_set> callback_error;
  solvers::RunHooks hooks;
};

GroundTruthOptions MakeOptions(int tracker_columns, const std::string& offset_model, double knot_spacing_s,
                               double search_range_s, double search_smoothing_s, double gravity_magnitude,
                               double outlier_threshold, int max_iterations, int num_threads,
                               const std::string& imu_model, double tracker_position_sigma_m,
                               double tracker_rotation_sigma_rad) {
  GroundTruthOptions o;
  o.tracker = tracker_columns == 7 ? solvers::TrackerKind::kPose : solvers::TrackerKind::kPosition;
  o.offset_model = ParseOffsetModel(offset_model);
  o.knot_spacing_s = knot_spacing_s;
  o.search_range_s = search_range_s;
  o.search_smoothing_s = search_smoothing_s;
  o.gravity_magnitude = gravity_magnitude;
  o.outlier_threshold = outlier_threshold;
  o.max_iterations = max_iterations;
  o.num_threads = num_threads;
  o.imu_model = ParseImuModel(imu_model);
  o.tracker_position_sigma_m = tracker_position_sigma_m;
  o.tracker_rotation_sigma_rad = tracker_rotation_sigma_rad;
  return o;
}

py::dict Align(const I64Array& imu_t_ns, const Eigen::MatrixXd& imu_values, const io::ImuNoise& noise,
               const I64Array& tracker_t_ns, const Eigen::MatrixXd& tracker_values,
               const std::string& offset_model, double knot_spacing_s, double search_range_s,
               double search_smoothing_s, double gravity_magnitude, double outlier_threshold,
               int max_iterations, int num_threads, const std::string& imu_model,
               double tracker_position_sigma_m, double tracker_rotation_sigma_rad, py::object progress) {
  const solvers::ImuSamples imu = MakeImu(imu_t_ns, imu_values);
  const solvers::TrackerSamples tr = MakeTracker(tracker_t_ns, tracker_values);
  const GroundTruthOptions o =
      MakeOptions(static_cast<int>(tracker_values.cols()), offset_model, knot_spacing_s, search_range_s,
                  search_smoothing_s, gravity_magnitude, outlier_threshold, max_iterations, num_threads,
                  imu_model, tracker_position_sigma_m, tracker_rotation_sigma_rad);
  PythonHooks hooks(std::move(progress));
  GroundTruthResult r;
  try {
    py::gil_scoped_release release;
    r = solvers::AlignGroundTruth(imu, noise, tr, o, hooks.hooks);
  } catch (const solvers::Interrupted&) {
    hooks.Rethrow();  // the progress callable raised: its exception, not an interrupt
    throw;            // Ctrl-C: the module's translator makes it KeyboardInterrupt
  }
  hooks.Rethrow();  // the callable raised at the last report, after the last interrupt poll
  return ResultDict(r, o);
}

}  // namespace

void BindGroundTruth(py::module_& m) {
  m.attr("default_gravity_magnitude") = kDefaultGravityMagnitude;  // m/s^2, calib/core/constants.h
  m.def(
      "align_groundtruth", &Align, py::arg("imu_t_ns"), py::arg("imu_values"), py::arg("noise"),
      py::arg("tracker_t_ns"), py::arg("tracker_values"), py::arg("offset_model") = "linear",
      py::arg("knot_spacing_s") = 10.0, py::arg("search_range_s") = 2.0, py::arg("search_smoothing_s") = 0.02,
      py::arg("gravity_magnitude") = kDefaultGravityMagnitude, py::arg("outlier_threshold") = 5.0,
      py::arg("max_iterations") = 30, py::arg("num_threads") = 1, py::arg("imu_model") = "calibrated",
      py::arg("tracker_position_sigma_m") = GroundTruthOptions{}.tracker_position_sigma_m,
      py::arg("tracker_rotation_sigma_rad") = GroundTruthOptions{}.tracker_rotation_sigma_rad,
      py::arg("progress") = py::none(),
      "Batch ground-truth alignment. tracker_values: N x 7 (pose: p, q wxyz) or N x 3 (position).\n"
      "progress: optional callable(dict(stage, stage_index, num_stages, iteration, max_iterations, cost)),\n"
      "called with the GIL at each stage start (iteration -1) and each solver iteration.\n"
      "Returns a dict (see eurocalib.groundtruth.align). Releases the GIL; Ctrl-C interrupts.");
  m.def(
      "groundtruth_angular_rate_rms",
      [](const I64Array& imu_t_ns, const Eigen::MatrixXd& imu_values, const I64Array& tracker_t_ns,
         const Eigen::MatrixXd& tracker_values, double offset_s, const Eigen::Matrix3d& rotation_BS,
         double smoothing_s) {
        const solvers::ImuSamples imu = MakeImu(imu_t_ns, imu_values);
        const solvers::TrackerSamples tr = MakeTracker(tracker_t_ns, tracker_values);
        if (tracker_values.cols() != 7)
          throw std::invalid_argument("angular-rate check needs a pose tracker");
        const Eigen::Quaterniond q(rotation_BS);
        py::gil_scoped_release release;
        return solvers::AngularRateRms(imu, tr, offset_s, q.normalized(), smoothing_s);
      },
      py::arg("imu_t_ns"), py::arg("imu_values"), py::arg("tracker_t_ns"), py::arg("tracker_values"),
      py::arg("offset_s"), py::arg("rotation_BS"), py::arg("smoothing_s") = 0.02,
      "RMS [rad/s] of |w_B - bias - R_BS w_S| at a given offset: checks a candidate R_BS against the gyro.");
}

}  // namespace eurocalib::python
