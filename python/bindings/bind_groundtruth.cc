// align-groundtruth: the batch ground-truth alignment (calib/solvers/groundtruth_alignment.h).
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

std::vector<TimestampNs> Stamps(const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& a) {
  return FromArray<std::int64_t>(a);
}

solvers::ImuSamples MakeImu(const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& t,
                            const Eigen::MatrixXd& values) {
  if (values.cols() != 6 || values.rows() != t.size()) {
    throw std::invalid_argument("IMU values must be N x 6 (gyro xyz, accel xyz) with N stamps");
  }
  solvers::ImuSamples imu;
  imu.t_ns = Stamps(t);
  imu.gyro = values.leftCols(3);
  imu.accel = values.rightCols(3);
  return imu;
}

solvers::TrackerSamples MakeTracker(const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& t,
                                    const Eigen::MatrixXd& values) {
  if ((values.cols() != 3 && values.cols() != 7) || values.rows() != t.size()) {
    throw std::invalid_argument("tracker values must be N x 7 (p xyz, q wxyz) or N x 3 (p xyz) with N stamps");
  }
  solvers::TrackerSamples tr;
  tr.t_ns = Stamps(t);
  tr.position = values.leftCols(3);
  if (values.cols() == 7) tr.orientation_wxyz = values.rightCols(4);
  return tr;
}

py::dict Stats(const solvers::ResidualStats& s) {
  py::dict d;
  d["rms"] = s.rms;
  d["p50"] = s.p50;
  d["p95"] = s.p95;
  d["max"] = s.max;
  return d;
}

const char* ModelName(solvers::OffsetModel m) {
  switch (m) {
    case solvers::OffsetModel::kConstant: return "constant";
    case solvers::OffsetModel::kLinear: return "linear";
    case solvers::OffsetModel::kPiecewiseLinear: return "piecewise-linear";
  }
  return "";
}

py::dict ToDict(const GroundTruthResult& r) {
  py::dict d;
  d["T_BS"] = r.body_from_sensor.ToMatrix();
  d["T_BS_cov"] = Eigen::MatrixXd(r.body_from_sensor_cov);
  d["gravity_in_tracker"] = Eigen::Vector3d(r.gravity_in_tracker);
  d["gravity_direction_std_deg"] = r.gravity_direction_std_deg;
  d["offset_model"] = ModelName(r.offset_model);
  d["offset_reference_ns"] = r.offset_reference_ns;
  d["knot_spacing_s"] = r.knot_spacing_s;
  d["offset_params"] = r.offset_params;
  d["offset_cov"] = r.offset_cov;
  d["state_t_ns"] = ToArray(r.state_t_ns);
  Eigen::MatrixXd gt(r.state_t_ns.size(), 16);
  gt << r.p_RB, r.q_RB_wxyz, r.v_RB, r.gyro_bias, r.accel_bias;
  d["groundtruth"] = gt;
  py::dict search;
  search["coarse_lag_s"] = r.search.coarse_lag_s;
  search["coarse_score"] = r.search.coarse_score;
  search["fine_lag_s"] = r.search.fine_lag_s;
  search["fine_score"] = r.search.fine_score;
  search["best_lag_s"] = r.search.best_lag_s;
  search["best_score"] = r.search.best_score;
  search["second_peak_score"] = r.search.second_peak_score;
  d["search"] = search;
  d["initial_rotation_BS_wxyz"] = Eigen::Vector4d(r.initial_rotation_BS.w(), r.initial_rotation_BS.x(),
                                                  r.initial_rotation_BS.y(), r.initial_rotation_BS.z());
  d["initial_gyro_bias"] = Eigen::Vector3d(r.initial_gyro_bias);
  d["angular_rate_rms_rad_s"] = r.angular_rate_rms_rad_s;
  d["imu_rotation_whitened"] = Stats(r.imu_rotation_whitened);
  d["imu_position_velocity_whitened"] = Stats(r.imu_position_velocity_whitened);
  d["imu_bias_whitened"] = Stats(r.imu_bias_whitened);
  d["tracker_position_m"] = Stats(r.tracker_position_m);
  d["tracker_rotation_rad"] = Stats(r.tracker_rotation_rad);
  d["tracker_position_sigma_m"] = r.tracker_position_sigma_m;
  d["tracker_rotation_sigma_rad"] = r.tracker_rotation_sigma_rad;
  d["residual_t_ns"] = ToArray(r.residual_t_ns);
  d["residual_position_m"] = r.residual_position_m;
  d["residual_rotation_rad"] = r.residual_rotation_rad;
  const auto& c = r.cleaning;
  py::dict cl;
  cl["num_input"] = c.num_input;
  cl["num_non_increasing"] = c.num_non_increasing;
  cl["num_jump_outliers"] = c.num_jump_outliers;
  cl["num_residual_outliers"] = c.num_residual_outliers;
  cl["num_outside_imu"] = c.num_outside_imu;
  cl["num_used"] = c.num_used;
  cl["num_dropouts"] = c.num_dropouts;
  cl["dropout_total_s"] = c.dropout_total_s;
  cl["longest_dropout_s"] = c.longest_dropout_s;
  cl["num_irregular"] = c.num_irregular;
  cl["nominal_period_s"] = c.nominal_period_s;
  cl["stamp_jitter_s"] = c.stamp_jitter_s;
  d["cleaning"] = cl;
  d["num_iterations"] = r.num_iterations;
  d["final_cost"] = r.final_cost;
  d["converged"] = r.converged;
  d["solve_time_s"] = r.solve_time_s;
  d["usable"] = r.usable;
  d["unusable_reason"] = r.unusable_reason;
  d["brief"] = r.BriefReport();
  return d;
}

}  // namespace

void BindGroundTruth(py::module_& m) {
  m.def(
      "align_groundtruth",
      [](const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& imu_t_ns,
         const Eigen::MatrixXd& imu_values, const io::ImuNoise& noise,
         const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& tracker_t_ns,
         const Eigen::MatrixXd& tracker_values, const std::string& offset_model, double knot_spacing_s,
         double search_range_s, double search_smoothing_s, double gravity_magnitude, double outlier_threshold,
         int max_iterations, int num_threads) {
        const solvers::ImuSamples imu = MakeImu(imu_t_ns, imu_values);
        const solvers::TrackerSamples tr = MakeTracker(tracker_t_ns, tracker_values);
        GroundTruthOptions o;
        o.tracker = tracker_values.cols() == 7 ? solvers::TrackerKind::kPose : solvers::TrackerKind::kPosition;
        if (offset_model == "constant") o.offset_model = solvers::OffsetModel::kConstant;
        else if (offset_model == "linear") o.offset_model = solvers::OffsetModel::kLinear;
        else if (offset_model == "piecewise-linear") o.offset_model = solvers::OffsetModel::kPiecewiseLinear;
        else throw std::invalid_argument("offset_model " + offset_model + " (expected constant, linear or piecewise-linear)");
        o.knot_spacing_s = knot_spacing_s;
        o.search_range_s = search_range_s;
        o.search_smoothing_s = search_smoothing_s;
        o.gravity_magnitude = gravity_magnitude;
        o.outlier_threshold = outlier_threshold;
        o.max_iterations = max_iterations;
        o.num_threads = num_threads;
        GroundTruthResult r;
        bool interrupted = false;
        {
          py::gil_scoped_release release;
          auto poll = [&interrupted]() { return interrupted = interrupted || InterruptRequested(); };
          try {
            r = solvers::AlignGroundTruth(imu, noise, tr, o, poll);
          } catch (const solvers::Interrupted&) {
          }
        }
        if (interrupted) throw py::error_already_set();
        return ToDict(r);
      },
      py::arg("imu_t_ns"), py::arg("imu_values"), py::arg("noise"), py::arg("tracker_t_ns"),
      py::arg("tracker_values"), py::arg("offset_model") = "linear", py::arg("knot_spacing_s") = 10.0,
      py::arg("search_range_s") = 2.0, py::arg("search_smoothing_s") = 0.02,
      py::arg("gravity_magnitude") = 9.80655, py::arg("outlier_threshold") = 5.0,
      py::arg("max_iterations") = 30, py::arg("num_threads") = 1,
      "Batch ground-truth alignment. tracker_values: N x 7 (pose: p, q wxyz) or N x 3 (position).\n"
      "Returns a dict (see eurocalib.groundtruth.align). Releases the GIL; Ctrl-C interrupts.");
  m.def(
      "groundtruth_angular_rate_rms",
      [](const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& imu_t_ns,
         const Eigen::MatrixXd& imu_values,
         const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& tracker_t_ns,
         const Eigen::MatrixXd& tracker_values, double offset_s, const Eigen::Matrix3d& rotation_BS,
         double smoothing_s) {
        const solvers::ImuSamples imu = MakeImu(imu_t_ns, imu_values);
        const solvers::TrackerSamples tr = MakeTracker(tracker_t_ns, tracker_values);
        if (tracker_values.cols() != 7) throw std::invalid_argument("angular-rate check needs a pose tracker");
        Eigen::Quaterniond q(rotation_BS);
        py::gil_scoped_release release;
        return solvers::AngularRateRms(imu, tr, offset_s, q.normalized(), smoothing_s);
      },
      py::arg("imu_t_ns"), py::arg("imu_values"), py::arg("tracker_t_ns"), py::arg("tracker_values"),
      py::arg("offset_s"), py::arg("rotation_BS"), py::arg("smoothing_s") = 0.02,
      "RMS [rad/s] of |w_B - bias - R_BS w_S| at a given offset: checks a candidate R_BS against the gyro.");
}

}  // namespace eurocalib::python
