// eurocalib._core camera-IMU calibration (calibrate-imu-camera): numpy in, dict of numpy out.
// The result structs are bound once as classes, each field with its Python name (SI units); the
// solver returns them as plain dicts (PropertiesDict).
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/solvers/camera_imu.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using solvers::CameraImuCameraInput;
using solvers::CameraImuCameraResult;
using solvers::CameraImuInput;
using solvers::CameraImuOptions;
using solvers::CameraImuResult;
using solvers::ImuModel;

CameraImuCameraInput CameraFromDict(const py::dict& c) {
  CameraImuCameraInput ci;
  ci.name = c["name"].cast<std::string>();
  ci.model.type = CameraModel::TypeFromDistortionModel(c["distortion_model"].cast<std::string>());
  ci.model.width = c["width"].cast<int>();
  ci.model.height = c["height"].cast<int>();
  ci.model.params = ParamsFromList(c["params"].cast<std::vector<double>>());
  ci.cam_from_ref = Rigid3d::FromMatrix(c["cam_from_ref"].cast<Eigen::Matrix4d>());
  ci.t_ns = FromArray<std::int64_t>(c["t_ns"].cast<I64Array>());
  ci.corner_id = FromArray<int>(c["corner_id"].cast<IntArray>());
  const Eigen::MatrixXd uv = c["uv"].cast<Eigen::MatrixXd>();
  if (uv.cols() != 2) throw std::invalid_argument("camera " + ci.name + ": uv must be K x 2");
  ci.uv = uv;
  return ci;
}

CameraImuInput InputFromArrays(const I64Array& imu_t_ns, const Eigen::MatrixXd& gyro,
                               const Eigen::MatrixXd& accel, const io::ImuNoise& noise,
                               const Eigen::MatrixXd& target_points, const py::list& cameras) {
  CameraImuInput in;
  in.imu_t_ns = FromArray<std::int64_t>(imu_t_ns);
  if (gyro.cols() != 3 || accel.cols() != 3) throw std::invalid_argument("gyro and accel must be N x 3");
  in.gyro = gyro;
  in.accel = accel;
  in.noise = noise;
  if (target_points.cols() != 3) throw std::invalid_argument("target_points must be M x 3");
  for (Eigen::Index i = 0; i < target_points.rows(); ++i)
    in.target_points.push_back(target_points.row(i).transpose());
  for (const auto& h : cameras) in.cameras.push_back(CameraFromDict(h.cast<py::dict>()));
  return in;
}

void BindHeld(py::module_& m) {
  using H = solvers::CameraImuHeldCalibration;
  py::class_<H>(m, "CameraImuHeldCalibration",
                "Calibration values held constant instead of estimated (calib/solvers/camera_imu.h).")
      .def(py::init<>())
      .def_property(
          "T_BS",
          [](const H& h) {
            py::list l;
            for (const auto& T : h.body_from_sensor) l.append(py::cast(T.ToMatrix()));
            return l;
          },
          [](H& h, const std::vector<Eigen::Matrix4d>& v) {
            h.body_from_sensor.clear();
            for (const auto& T : v) h.body_from_sensor.push_back(Rigid3d::FromMatrix(T));
          },
          "per camera body_from_sensor (4x4); empty: estimated")
      .def_readwrite("time_offset_s", &H::time_offset_s, "per camera; empty: estimated")
      .def_readwrite("imu_matrices", &H::imu_matrices,
                     "hold gyro_matrix and accel_matrix (scale-misalignment)")
      .def_readwrite("steps", &H::steps, "report each camera's held_step (default true)")
      .def_readwrite("gyro_matrix", &H::gyro_matrix)
      .def_readwrite("accel_matrix", &H::accel_matrix);
}

void BindOptions(py::module_& m) {
  py::class_<CameraImuOptions>(m, "CameraImuOptions",
                               "Options of calibrate_camera_imu (calib/solvers/camera_imu.h).")
      .def(py::init<>())
      .def_readwrite("spline_order", &CameraImuOptions::spline_order)
      .def_readwrite("knot_spacing_s", &CameraImuOptions::knot_spacing_s)
      .def_readwrite("bias_knot_spacing_s", &CameraImuOptions::bias_knot_spacing_s)
      .def_readwrite("gravity_magnitude", &CameraImuOptions::gravity_magnitude,
                     "|g| m/s^2: the estimate's start, and its value where held")
      .def_readwrite("estimate_gravity_magnitude", &CameraImuOptions::estimate_gravity_magnitude,
                     "estimate |g| (false: held at gravity_magnitude)")
      .def_readwrite("max_time_offset_s", &CameraImuOptions::max_time_offset_s)
      .def_readwrite("estimate_time_offset", &CameraImuOptions::estimate_time_offset)
      .def_readwrite("refine_camera_chain", &CameraImuOptions::refine_camera_chain)
      .def_property(
          "imu_model", [](const CameraImuOptions& o) { return ImuModelName(o.imu_model); },
          [](CameraImuOptions& o, const std::string& v) { o.imu_model = ParseImuModel(v); })
      .def_readwrite("exact_reprojection", &CameraImuOptions::exact_reprojection)
      .def_readwrite("min_corners_per_frame", &CameraImuOptions::min_corners_per_frame)
      .def_readwrite("outlier_threshold_sigma", &CameraImuOptions::outlier_threshold_sigma)
      .def_readwrite("max_iterations", &CameraImuOptions::max_iterations)
      .def_readwrite("num_threads", &CameraImuOptions::num_threads)
      .def_readwrite("max_rotation_std_deg", &CameraImuOptions::max_rotation_std_deg)
      .def_readwrite("max_translation_std_mm", &CameraImuOptions::max_translation_std_mm)
      .def_readwrite("max_time_offset_std_s", &CameraImuOptions::max_time_offset_std_s)
      .def_readwrite("min_rotation_excitation_rad_s", &CameraImuOptions::min_rotation_excitation_rad_s)
      .def_readwrite("imu_model_check_p_value", &CameraImuOptions::imu_model_check_p_value)
      .def_readwrite("imu_model_check_max_std", &CameraImuOptions::imu_model_check_max_std)
      .def_readwrite("max_target_scale_error", &CameraImuOptions::max_target_scale_error)
      .def_readwrite("held", &CameraImuOptions::held)
      .def("check", &CameraImuOptions::Check);
}

void BindCameraResult(py::module_& m) {
  using C = CameraImuCameraResult;
  py::class_<C>(m, "CameraImuCameraResult", "One camera of a camera-IMU result (calib/solvers/camera_imu.h).")
      .def_readonly("name", &C::name)
      .def_property_readonly("T_BS", [](const C& c) { return c.body_from_sensor.ToMatrix(); })
      .def_property_readonly("T_BS_initial", [](const C& c) { return c.body_from_sensor_initial.ToMatrix(); })
      .def_readonly("T_BS_covariance", &C::body_from_sensor_covariance,
                    "[rotation (rad, body frame), translation (m)]")
      .def_readonly("rotation_std_rad", &C::rotation_std, "per body axis")
      .def_readonly("translation_std_m", &C::translation_std, "per body axis")
      .def_readonly("rotation_std_total_rad", &C::rotation_std_total)
      .def_readonly("translation_std_total_m", &C::translation_std_total)
      .def_readonly("T_BS_covariance_white", &C::body_from_sensor_covariance_white,
                    "S^-1, as if the residuals were independent; T_BS_covariance is the sandwich")
      .def_readonly("rotation_std_white_rad", &C::rotation_std_white)
      .def_readonly("translation_std_white_m", &C::translation_std_white)
      .def_readonly("rotation_std_total_white_rad", &C::rotation_std_total_white)
      .def_readonly("translation_std_total_white_m", &C::translation_std_total_white)
      .def_readonly("residual_autocorrelation", &C::residual_autocorrelation)
      .def_readonly("time_offset_s", &C::time_offset_s)
      .def_readonly("time_offset_std_s", &C::time_offset_std_s)
      .def_readonly("time_offset_std_white_s", &C::time_offset_std_white_s)
      .def_readonly("held_step", &C::held_step,
                    "held mode: Gauss-Newton step from the held T_BS [rotation rad, translation m]")
      .def_readonly("held_time_offset_step_s", &C::held_time_offset_step_s, "held mode: from the held offset")
      .def_readonly("time_offset_initial_s", &C::time_offset_initial_s)
      .def_readonly("time_offset_correlation", &C::time_offset_correlation)
      .def_readonly("reprojection_rms_px", &C::reprojection_rms_px)
      .def_readonly("pixel_sigma_px", &C::pixel_sigma_px)
      .def_readonly("variance_scale", &C::variance_scale)
      .def_readonly("num_frames", &C::num_frames)
      .def_readonly("num_frames_rejected", &C::num_frames_rejected)
      .def_readonly("num_corners", &C::num_corners)
      .def_readonly("num_outliers", &C::num_outliers)
      .def_property_readonly("residual_t_s", [](const C& c) { return ToArray(c.residual_t_s); })
      .def_readonly("residual_px", &C::residual_px);
}

void BindResult(py::module_& m) {
  using R = CameraImuResult;
  py::class_<R>(m, "CameraImuResult", "A camera-IMU result (calib/solvers/camera_imu.h); SI units.")
      .def_readonly("t0_ns", &R::t0_ns)
      .def_property_readonly("cameras",
                             [](const R& r) {
                               py::list l;
                               for (const auto& c : r.cameras) l.append(PropertiesDict(py::cast(c)));
                               return l;
                             })
      .def_readonly("gravity_in_target", &R::gravity_in_target)
      .def_readonly("gravity_direction_std_rad", &R::gravity_direction_std, "of its 2-dof tilt")
      .def_readonly("gravity_direction_std_white_rad", &R::gravity_direction_std_white)
      .def_readonly("gravity_magnitude", &R::gravity_magnitude, "|g| of the solution, m/s^2")
      .def_readonly("gravity_magnitude_estimated", &R::gravity_magnitude_estimated,
                    "false: held at options.gravity_magnitude")
      .def_readonly("gravity_magnitude_std", &R::gravity_magnitude_std, "m/s^2, 0 when held")
      .def_readonly("gravity_magnitude_std_white", &R::gravity_magnitude_std_white)
      .def_readonly("gyro_sigma", &R::gyro_sigma)
      .def_readonly("accel_sigma", &R::accel_sigma)
      .def_readonly("gyro_rms_sigma", &R::gyro_rms_sigma)
      .def_readonly("accel_rms_sigma", &R::accel_rms_sigma)
      .def_readonly("gyro_bias_mean", &R::gyro_bias_mean)
      .def_readonly("accel_bias_mean", &R::accel_bias_mean)
      .def_readonly("gyro_matrix", &R::gyro_matrix)
      .def_readonly("accel_matrix", &R::accel_matrix)
      .def_readonly("gyro_matrix_std", &R::gyro_matrix_std)
      .def_readonly("accel_matrix_std", &R::accel_matrix_std)
      .def_readonly("gyro_matrix_std_white", &R::gyro_matrix_std_white)
      .def_readonly("accel_matrix_std_white", &R::accel_matrix_std_white)
      .def_readonly("covariance_bandwidth_s", &R::covariance_bandwidth_s)
      .def_readonly("gyro_residual_autocorrelation", &R::gyro_residual_autocorrelation)
      .def_readonly("accel_residual_autocorrelation", &R::accel_residual_autocorrelation)
      .def_readonly("rotation_excitation_rad_s", &R::rotation_excitation_rad_s)
      .def_readonly("acceleration_excitation_m_s2", &R::acceleration_excitation_m_s2)
      .def_readonly("gyro_variance_scale", &R::gyro_variance_scale)
      .def_readonly("accel_variance_scale", &R::accel_variance_scale)
      .def_readonly("imu_model_score", &R::imu_model_score)
      .def_readonly("imu_model_score_dof", &R::imu_model_score_dof)
      .def_readonly("imu_model_score_white", &R::imu_model_score_white)
      .def_readonly("imu_model_score_p_value", &R::imu_model_score_p_value)
      .def_readonly("imu_model_misspecified", &R::imu_model_misspecified)
      .def_readonly("imu_model_check", &R::imu_model_check)
      .def_readonly("imu_model_check_skipped", &R::imu_model_check_skipped)
      .def_readonly("imu_model_check_max_std", &R::imu_model_check_max_std)
      .def_property_readonly("imu_model", [](const R& r) { return ImuModelName(r.imu_model); })
      .def_readonly("calibrated_fit_available", &R::calibrated_fit_available)
      .def_property_readonly("calibrated_fit_T_BS",
                             [](const R& r) {
                               py::list l;
                               for (const auto& T : r.calibrated_fit_body_from_sensor)
                                 l.append(py::cast(T.ToMatrix()));
                               return l;
                             })
      .def_readonly("calibrated_fit_gyro_rms_sigma", &R::calibrated_fit_gyro_rms_sigma)
      .def_readonly("calibrated_fit_accel_rms_sigma", &R::calibrated_fit_accel_rms_sigma)
      .def_readonly("calibrated_fit_cost", &R::calibrated_fit_cost)
      .def_readonly("target_scale", &R::target_scale)
      .def_readonly("target_scale_std", &R::target_scale_std)
      .def_readonly("target_scale_score", &R::target_scale_score)
      .def_readonly("target_scale_p_value", &R::target_scale_p_value)
      .def_readonly("target_scale_wrong", &R::target_scale_wrong)
      .def_readonly("target_scale_check", &R::target_scale_check)
      .def_property_readonly("imu_t_s", [](const R& r) { return ToArray(r.imu_t_s); })
      .def_readonly("gyro_measured", &R::gyro_measured)
      .def_readonly("gyro_predicted", &R::gyro_predicted)
      .def_readonly("accel_measured", &R::accel_measured)
      .def_readonly("accel_predicted", &R::accel_predicted)
      .def_readonly("gyro_bias", &R::gyro_bias)
      .def_readonly("accel_bias", &R::accel_bias)
      .def_readonly("spline_start_s", &R::spline_start_s)
      .def_readonly("spline_end_s", &R::spline_end_s)
      .def_readonly("num_pose_knots", &R::num_pose_knots)
      .def_readonly("num_bias_knots", &R::num_bias_knots)
      .def_readonly("num_iterations", &R::num_iterations)
      .def_readonly("final_cost", &R::final_cost)
      .def_readonly("stage_seconds", &R::stage_seconds)
      .def_property_readonly("problems", [](const R& r) { return r.trust.problems; })
      .def_property_readonly("warnings", [](const R& r) { return r.trust.warnings; })
      .def_property_readonly("brief_report", &R::BriefReport);
}

}  // namespace

void BindCameraImu(py::module_& m) {
  BindHeld(m);
  BindOptions(m);
  BindCameraResult(m);
  BindResult(m);
  m.def(
      "calibrate_camera_imu",
      [](const I64Array& imu_t_ns, const Eigen::MatrixXd& gyro, const Eigen::MatrixXd& accel,
         const io::ImuNoise& noise, const Eigen::MatrixXd& target_points, const py::list& cameras,
         const CameraImuOptions& options, const py::object& progress) {
        const CameraImuInput in = InputFromArrays(imu_t_ns, gyro, accel, noise, target_points, cameras);
        PythonHooks hooks(progress);
        return PropertiesDict(
            py::cast(hooks.Run([&] { return CalibrateCameraImu(in, options, hooks.hooks()); })));
      },
      py::arg("imu_t_ns"), py::arg("gyro"), py::arg("accel"), py::arg("noise"), py::arg("target_points"),
      py::arg("cameras"), py::arg("options") = CameraImuOptions(), py::arg("progress") = py::none(),
      "Camera-IMU extrinsics and time offsets (calib/solvers/camera_imu.h). noise: ImuNoise; cameras: list "
      "of\n"
      "dicts with name, distortion_model, width, height, params[8], cam_from_ref (4x4), t_ns, corner_id,\n"
      "uv (K x 2). Returns a dict with the fields of CameraImuResult (SI units; cameras: dicts of\n"
      "CameraImuCameraResult). progress: optional callable, called with the GIL and a dict {stage,\n"
      "stage_index, num_stages, iteration, max_iterations, cost} at each stage start and Ceres iteration.\n"
      "Ctrl-C raises KeyboardInterrupt.");
}

}  // namespace eurocalib::python
