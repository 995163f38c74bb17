// align-groundtruth: the batch ground-truth alignment (calib/solvers/groundtruth_alignment.h).
#include <pybind11/eigen.h>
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
      py::arg("gravity_magnitude") = py::dict(py::arg("value_m_s2") = r.gravity_magnitude,
                                              py::arg("estimated") = r.gravity_magnitude_estimated,
                                              py::arg("std_m_s2") = r.gravity_magnitude_std,
                                              py::arg("std_white_m_s2") = r.gravity_magnitude_std_white),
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

const char* TrackerKindName(solvers::TrackerKind k) {
  return k == solvers::TrackerKind::kPose ? "pose" : "position";
}

solvers::TrackerKind ParseTrackerKind(const std::string& name) {
  if (name == "pose") return solvers::TrackerKind::kPose;
  if (name == "position") return solvers::TrackerKind::kPosition;
  throw std::invalid_argument("tracker " + name + " (expected pose or position)");
}

// GroundTruthOptions as a class: its default instance is the one home of every default (the
// Python API and the CLI pass None for "keep it", and --help reads the defaults from here).
void BindOptions(py::module_& m) {
  using O = GroundTruthOptions;
  py::class_<O>(m, "GroundTruthOptions",
                "Options of align_groundtruth (calib/solvers/groundtruth_alignment.h); SI units.")
      .def(py::init<>())
      .def_property(
          "tracker", [](const O& o) { return TrackerKindName(o.tracker); },
          [](O& o, const std::string& v) { o.tracker = ParseTrackerKind(v); },
          "pose | position (align_groundtruth sets it from the tracker columns)")
      .def_property(
          "offset_model", [](const O& o) { return OffsetModelName(o.offset_model); },
          [](O& o, const std::string& v) { o.offset_model = ParseOffsetModel(v); },
          "constant | linear | piecewise-linear")
      .def_readwrite("knot_spacing_s", &O::knot_spacing_s)
      .def_readwrite("search_range_s", &O::search_range_s)
      .def_readwrite("search_coarse_step_s", &O::search_coarse_step_s)
      .def_readwrite("search_smoothing_s", &O::search_smoothing_s)
      .def_readwrite("gravity_magnitude", &O::gravity_magnitude)
      .def_readwrite("estimate_gravity_magnitude", &O::estimate_gravity_magnitude)
      .def_readwrite("max_tracker_rate_rad_s", &O::max_tracker_rate_rad_s)
      .def_readwrite("max_tracker_speed_m_s", &O::max_tracker_speed_m_s)
      .def_readwrite("outlier_threshold", &O::outlier_threshold)
      .def_readwrite("dropout_factor", &O::dropout_factor)
      .def_readwrite("irregular_fraction", &O::irregular_fraction)
      .def_readwrite("min_segment_s", &O::min_segment_s)
      .def_property(
          "imu_model", [](const O& o) { return ImuModelName(o.imu_model); },
          [](O& o, const std::string& v) { o.imu_model = ParseImuModel(v); },
          "calibrated | scale-misalignment | auto")
      .def_readwrite("imu_model_check_p_value", &O::imu_model_check_p_value)
      .def_readwrite("imu_model_check_robust", &O::imu_model_check_robust)
      .def_readwrite("max_imu_matrix_std", &O::max_imu_matrix_std)
      .def_readwrite("max_imu_matrix_deviation", &O::max_imu_matrix_deviation)
      .def_readwrite("max_iterations", &O::max_iterations)
      .def_readwrite("tracker_position_sigma_m", &O::tracker_position_sigma_m)
      .def_readwrite("tracker_rotation_sigma_rad", &O::tracker_rotation_sigma_rad)
      .def_readwrite("max_tracker_noise_ratio", &O::max_tracker_noise_ratio)
      .def_readwrite("max_tracker_whitened_rms", &O::max_tracker_whitened_rms)
      .def_readwrite("max_outlier_fraction", &O::max_outlier_fraction)
      .def_readwrite("max_imu_chi2_per_n", &O::max_imu_chi2_per_n)
      .def("check", &O::Check);
}

py::dict Align(const I64Array& imu_t_ns, const Eigen::MatrixXd& imu_values, const io::ImuNoise& noise,
               const I64Array& tracker_t_ns, const Eigen::MatrixXd& tracker_values,
               const GroundTruthOptions& options, const py::object& progress) {
  const solvers::ImuSamples imu = MakeImu(imu_t_ns, imu_values);
  const solvers::TrackerSamples tr = MakeTracker(tracker_t_ns, tracker_values);
  GroundTruthOptions o = options;
  o.tracker = tracker_values.cols() == 7 ? solvers::TrackerKind::kPose : solvers::TrackerKind::kPosition;
  const PythonHooks hooks(progress);
  GroundTruthResult r;
  {
    py::gil_scoped_release release;
    r = solvers::AlignGroundTruth(imu, noise, tr, o, hooks.hooks());
  }
  hooks.RaisePending();  // the progress callable raised after the last interrupt poll
  return ResultDict(r, o);
}

}  // namespace

void BindGroundTruth(py::module_& m) {
  BindOptions(m);
  m.def(
      "align_groundtruth", &Align, py::arg("imu_t_ns"), py::arg("imu_values"), py::arg("noise"),
      py::arg("tracker_t_ns"), py::arg("tracker_values"), py::arg("options") = GroundTruthOptions(),
      py::arg("progress") = py::none(),
      "Batch ground-truth alignment. tracker_values: N x 7 (pose: p, q wxyz) or N x 3 (position);\n"
      "options: GroundTruthOptions (its tracker is set from the columns).\n"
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
