// eurocalib._core camera-IMU calibration (calibrate-imu-camera): numpy in, dict of numpy out.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/solvers/camera_imu.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using solvers::CameraImuCameraInput;
using solvers::CameraImuInput;
using solvers::CameraImuOptions;
using solvers::CameraImuResult;
using solvers::ImuModel;

Eigen::Matrix4d ToMatrix(const Rigid3d& t) { return t.ToMatrix(); }

CameraModel ModelFromDict(const py::dict& d) {
  CameraModel m;
  m.type = CameraModel::TypeFromDistortionModel(d["distortion_model"].cast<std::string>());
  m.width = d["width"].cast<int>();
  m.height = d["height"].cast<int>();
  const auto p = d["params"].cast<std::vector<double>>();
  if (p.size() != kNumCameraParams) throw std::invalid_argument("camera params: expected 8 numbers [fu fv cu cv d0..d3]");
  std::copy(p.begin(), p.end(), m.params.begin());
  return m;
}

py::dict ResultToDict(const CameraImuResult& r) {
  py::dict d;
  d["t0_ns"] = r.t0_ns;
  py::list cams;
  for (const auto& c : r.cameras) {
    py::dict e;
    e["name"] = c.name;
    e["T_BS"] = ToMatrix(c.body_from_cam);
    e["T_BS_initial"] = ToMatrix(c.body_from_cam_initial);
    e["pose_covariance"] = c.pose_covariance;
    e["rotation_std_deg"] = c.rotation_std_deg;
    e["translation_std_mm"] = c.translation_std_mm;
    e["rotation_axis_std_deg"] = c.rotation_axis_std_deg;
    e["translation_axis_std_mm"] = c.translation_axis_std_mm;
    e["time_offset_s"] = c.time_offset_s;
    e["time_offset_std_s"] = c.time_offset_std_s;
    e["time_offset_initial_s"] = c.time_offset_initial_s;
    e["time_offset_correlation"] = c.time_offset_correlation;
    e["reprojection_rms_px"] = c.reprojection_rms_px;
    e["pixel_sigma"] = c.pixel_sigma;
    e["variance_scale"] = c.variance_scale;
    e["num_frames"] = c.num_frames;
    e["num_frames_rejected"] = c.num_frames_rejected;
    e["num_corners"] = c.num_corners;
    e["num_outliers"] = c.num_outliers;
    e["residual_t_s"] = py::array_t<double>(py::cast(c.residual_t_s));
    e["residual_px"] = Eigen::MatrixXd(c.residual_px);
    cams.append(e);
  }
  d["cameras"] = cams;
  d["gravity_in_target"] = r.gravity_in_target;
  d["gravity_direction_std_deg"] = r.gravity_direction_std_deg;
  d["gyro_sigma"] = r.gyro_sigma;
  d["accel_sigma"] = r.accel_sigma;
  d["gyro_rms_sigma"] = r.gyro_rms_sigma;
  d["accel_rms_sigma"] = r.accel_rms_sigma;
  d["gyro_bias_mean"] = r.gyro_bias_mean;
  d["accel_bias_mean"] = r.accel_bias_mean;
  d["gyro_matrix"] = r.gyro_matrix;
  d["accel_matrix"] = r.accel_matrix;
  d["gyro_matrix_std"] = r.gyro_matrix_std;
  d["accel_matrix_std"] = r.accel_matrix_std;
  d["rotation_excitation_rad_s"] = r.rotation_excitation_rad_s;
  d["acceleration_excitation_m_s2"] = r.acceleration_excitation_m_s2;
  d["gyro_variance_scale"] = r.gyro_variance_scale;
  d["accel_variance_scale"] = r.accel_variance_scale;
  d["imu_model_score"] = r.imu_model_score;
  d["imu_model_score_dof"] = r.imu_model_score_dof;
  d["imu_model_score_p_value"] = r.imu_model_score_p_value;
  d["imu_model_misspecified"] = r.imu_model_misspecified;
  d["imu_t_s"] = py::array_t<double>(py::cast(r.imu_t_s));
  d["gyro_measured"] = Eigen::MatrixXd(r.gyro_measured);
  d["gyro_predicted"] = Eigen::MatrixXd(r.gyro_predicted);
  d["accel_measured"] = Eigen::MatrixXd(r.accel_measured);
  d["accel_predicted"] = Eigen::MatrixXd(r.accel_predicted);
  d["gyro_bias"] = Eigen::MatrixXd(r.gyro_bias);
  d["accel_bias"] = Eigen::MatrixXd(r.accel_bias);
  d["spline_start_s"] = r.spline_start_s;
  d["spline_end_s"] = r.spline_end_s;
  d["num_pose_knots"] = r.num_pose_knots;
  d["num_bias_knots"] = r.num_bias_knots;
  d["num_iterations"] = r.num_iterations;
  d["final_cost"] = r.final_cost;
  d["stage_seconds"] = r.stage_seconds;
  d["problems"] = r.trust.problems;
  d["warnings"] = r.trust.warnings;
  d["brief_report"] = r.BriefReport();
  return d;
}

}  // namespace

void BindCameraImu(py::module_& m) {
  py::class_<CameraImuOptions>(m, "CameraImuOptions", "Options of calibrate_camera_imu (calib/solvers/camera_imu.h).")
      .def(py::init<>())
      .def_readwrite("spline_order", &CameraImuOptions::spline_order)
      .def_readwrite("knot_spacing_s", &CameraImuOptions::knot_spacing_s)
      .def_readwrite("bias_knot_spacing_s", &CameraImuOptions::bias_knot_spacing_s)
      .def_readwrite("gravity_magnitude", &CameraImuOptions::gravity_magnitude)
      .def_readwrite("max_time_offset_s", &CameraImuOptions::max_time_offset_s)
      .def_readwrite("estimate_time_offset", &CameraImuOptions::estimate_time_offset)
      .def_readwrite("refine_camera_chain", &CameraImuOptions::refine_camera_chain)
      .def_property(
          "imu_model",
          [](const CameraImuOptions& o) {
            return o.imu_model == ImuModel::kCalibrated ? std::string("calibrated") : std::string("scale-misalignment");
          },
          [](CameraImuOptions& o, const std::string& v) {
            if (v == "calibrated") o.imu_model = ImuModel::kCalibrated;
            else if (v == "scale-misalignment") o.imu_model = ImuModel::kScaleMisalignment;
            else throw std::invalid_argument("imu_model: expected calibrated or scale-misalignment, got " + v);
          })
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
      .def("check", &CameraImuOptions::Check);

  m.def(
      "calibrate_camera_imu",
      [](const py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>& imu_t_ns,
         const Eigen::MatrixXd& gyro, const Eigen::MatrixXd& accel, const py::dict& noise,
         const Eigen::MatrixXd& target_points, const py::list& cameras, const CameraImuOptions& options,
         const py::object& progress) {
        CameraImuInput in;
        in.imu_t_ns = FromArray<std::int64_t>(imu_t_ns);
        if (gyro.cols() != 3 || accel.cols() != 3) throw std::invalid_argument("gyro and accel must be N x 3");
        in.gyro = gyro;
        in.accel = accel;
        in.noise.gyroscope_noise_density = noise["gyroscope_noise_density"].cast<double>();
        in.noise.gyroscope_random_walk = noise["gyroscope_random_walk"].cast<double>();
        in.noise.accelerometer_noise_density = noise["accelerometer_noise_density"].cast<double>();
        in.noise.accelerometer_random_walk = noise["accelerometer_random_walk"].cast<double>();
        if (target_points.cols() != 3) throw std::invalid_argument("target_points must be M x 3");
        for (Eigen::Index i = 0; i < target_points.rows(); ++i) in.target_points.push_back(target_points.row(i).transpose());
        for (const auto& h : cameras) {
          const py::dict c = h.cast<py::dict>();
          CameraImuCameraInput ci;
          ci.name = c["name"].cast<std::string>();
          ci.model = ModelFromDict(c);
          ci.cam_from_ref = Rigid3d::FromMatrix(c["cam_from_ref"].cast<Eigen::Matrix4d>());
          ci.t_ns = FromArray<std::int64_t>(c["t_ns"].cast<py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>>());
          ci.corner_id = FromArray<int>(c["corner_id"].cast<py::array_t<int, py::array::c_style | py::array::forcecast>>());
          const Eigen::MatrixXd uv = c["uv"].cast<Eigen::MatrixXd>();
          if (uv.cols() != 2) throw std::invalid_argument("camera " + ci.name + ": uv must be K x 2");
          ci.uv = uv;
          in.cameras.push_back(std::move(ci));
        }
        const PythonHooks hooks(progress);
        CameraImuResult r;
        {
          py::gil_scoped_release release;
          r = CalibrateCameraImu(in, options, hooks.hooks());
        }
        hooks.RaisePending();
        return ResultToDict(r);
      },
      py::arg("imu_t_ns"), py::arg("gyro"), py::arg("accel"), py::arg("noise"), py::arg("target_points"),
      py::arg("cameras"), py::arg("options") = CameraImuOptions(), py::arg("progress") = py::none(),
      "Camera-IMU extrinsics and time offsets (calib/solvers/camera_imu.h). cameras: list of dicts with "
      "name, distortion_model, width, height, params[8], cam_from_ref (4x4), t_ns, corner_id, uv (K x 2).\n"
      "progress: optional callable, called with the GIL and a dict {stage, stage_index, num_stages,\n"
      "iteration, max_iterations, cost} at each stage start and Ceres iteration. Ctrl-C raises\n"
      "KeyboardInterrupt.");
}

}  // namespace eurocalib::python
