// eurocalib._core camera: camera models (vectorised projection) and the joint camera
// calibration of calib/solvers/camera_calibration.h. Arrays in and out are numpy.
#include <Python.h>
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/camera/camera_model.h"
#include "calib/solvers/camera_calibration.h"
#include "calib/solvers/pose_init.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using solvers::CameraCalibrationOptions;
using solvers::CameraCalibrationResult;
using solvers::CameraObservations;
using I64Array = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using IntArray = py::array_t<int, py::array::c_style | py::array::forcecast>;

CameraModelType ModelFromName(const std::string& name) {
  if (name == "pinhole-radtan") return CameraModelType::kPinholeRadtan;
  if (name == "pinhole-equi") return CameraModelType::kPinholeEqui;
  throw std::invalid_argument("unknown camera model '" + name + "' (expected pinhole-radtan or pinhole-equi)");
}
std::string ModelName(CameraModelType t) {
  return t == CameraModelType::kPinholeRadtan ? "pinhole-radtan" : "pinhole-equi";
}

py::array_t<bool> ToBoolArray(const std::vector<bool>& v) {
  py::array_t<bool> a(static_cast<py::ssize_t>(v.size()));
  for (size_t i = 0; i < v.size(); ++i) a.mutable_data()[i] = v[i];
  return a;
}

Eigen::Matrix4d Matrix(const Rigid3d& t) { return t.ToMatrix(); }

}  // namespace

void BindCamera(py::module_& m) {
  py::class_<CameraModel>(m, "CameraModel",
                          "Pinhole camera with radtan or equidistant distortion (calib/camera/camera_model.h).\n"
                          "params = [fu, fv, cu, cv, d0, d1, d2, d3]; pixel (0, 0) is the centre of the top-left pixel.")
      .def(py::init([](const std::string& model, int width, int height, const std::array<double, 8>& params) {
             CameraModel c;
             c.type = ModelFromName(model);
             c.width = width;
             c.height = height;
             c.params = params;
             return c;
           }),
           py::arg("model"), py::arg("width"), py::arg("height"), py::arg("params"))
      .def_property_readonly("model", [](const CameraModel& c) { return ModelName(c.type); })
      .def_readwrite("width", &CameraModel::width)
      .def_readwrite("height", &CameraModel::height)
      .def_readwrite("params", &CameraModel::params)
      .def(
          "project",
          [](const CameraModel& c, const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>& points) {
            Eigen::MatrixX2d uv(points.rows(), 2);
            std::vector<bool> ok(points.rows());
            for (int i = 0; i < points.rows(); ++i) {
              Eigen::Vector2d p;
              ok[i] = c.Project(points.row(i).transpose(), &p);
              if (!ok[i]) p.setConstant(NAN);
              uv.row(i) = p.transpose();
            }
            return py::make_tuple(uv, ToBoolArray(ok));
          },
          py::arg("points_in_cam"), "float[N, 3] -> (uv float[N, 2], valid bool[N]); NaN where invalid.")
      .def(
          "unproject",
          [](const CameraModel& c, const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>& uv) {
            Eigen::MatrixX3d rays(uv.rows(), 3);
            std::vector<bool> ok(uv.rows());
            for (int i = 0; i < uv.rows(); ++i) {
              Eigen::Vector3d r;
              ok[i] = c.Unproject(uv.row(i).transpose(), &r);
              if (!ok[i]) r.setConstant(NAN);
              rays.row(i) = r.transpose();
            }
            return py::make_tuple(rays, ToBoolArray(ok));
          },
          py::arg("uv"), "float[N, 2] -> (rays with z = 1 float[N, 3], valid bool[N]).");

  m.def(
      "estimate_planar_target_pose",
      [](const CameraModel& camera, const Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>& uv,
         const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>& points, double max_rms_px,
         double pixel_sigma_px) -> py::object {
        std::vector<Eigen::Vector2d> u;
        std::vector<Eigen::Vector3d> p;
        for (int i = 0; i < uv.rows(); ++i) u.push_back(uv.row(i).transpose());
        for (int i = 0; i < points.rows(); ++i) p.push_back(points.row(i).transpose());
        solvers::PlanarPoseOptions o;
        o.max_rms_px = max_rms_px;
        o.pixel_sigma_px = pixel_sigma_px;
        auto pose = solvers::EstimatePlanarTargetPose(camera, u, p, o);
        if (!pose) return py::none();
        py::dict d;
        d["cam_from_target"] = Matrix(pose->cam_from_target);
        d["rms_px"] = pose->rms_px;
        d["num_points"] = pose->num_points;
        d["information"] = pose->information;
        return d;
      },
      py::arg("camera"), py::arg("uv"), py::arg("points_in_target"), py::arg("max_rms_px") = 10.0,
      py::arg("pixel_sigma_px") = 1.0,
      "Pose of a planar target (z = 0) from one frame (calib/solvers/pose_init.h): dict(cam_from_target\n"
      "4x4, rms_px, num_points, information 6x6 = J^T J / pixel_sigma_px^2 in [rotation (left, camera\n"
      "frame, rad), translation (m)]) or None.");

  py::class_<CameraCalibrationOptions>(m, "CameraCalibrationOptions",
                                       "Options of calibrate_cameras (calib/solvers/camera_calibration.h).")
      .def(py::init<>())
      .def_property(
          "model", [](const CameraCalibrationOptions& o) { return ModelName(o.model); },
          [](CameraCalibrationOptions& o, const std::string& s) { o.model = ModelFromName(s); })
      .def_readwrite("min_corners_per_frame", &CameraCalibrationOptions::min_corners_per_frame)
      .def_readwrite("min_frames", &CameraCalibrationOptions::min_frames)
      .def_readwrite("min_shared_frames", &CameraCalibrationOptions::min_shared_frames)
      .def_readwrite("max_init_frames", &CameraCalibrationOptions::max_init_frames)
      .def_readwrite("huber_px", &CameraCalibrationOptions::huber_px)
      .def_readwrite("outlier_sigmas", &CameraCalibrationOptions::outlier_sigmas)
      .def_readwrite("outlier_min_px", &CameraCalibrationOptions::outlier_min_px)
      .def_readwrite("max_pose_rms_px", &CameraCalibrationOptions::max_pose_rms_px)
      .def_readwrite("coverage_grid", &CameraCalibrationOptions::coverage_grid)
      .def_readwrite("min_coverage", &CameraCalibrationOptions::min_coverage)
      .def_readwrite("min_scaled_rcond", &CameraCalibrationOptions::min_scaled_rcond)
      .def_readwrite("max_relative_focal_std", &CameraCalibrationOptions::max_relative_focal_std)
      .def_readwrite("max_iterations", &CameraCalibrationOptions::max_iterations)
      .def("check", &CameraCalibrationOptions::Check);

  m.def(
      "calibrate_cameras",
      [](const std::vector<py::dict>& cameras, const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>& points,
         const CameraCalibrationOptions& options, const py::object& progress) {
        std::vector<CameraObservations> obs;
        for (const py::dict& d : cameras) {
          CameraObservations o;
          o.name = d["name"].cast<std::string>();
          o.width = d["width"].cast<int>();
          o.height = d["height"].cast<int>();
          const auto t = d["t_ns"].cast<I64Array>();
          const auto id = d["corner_id"].cast<IntArray>();
          o.detections.t_ns.assign(t.data(), t.data() + t.size());
          o.detections.corner_id.assign(id.data(), id.data() + id.size());
          o.detections.uv = d["uv"].cast<Eigen::MatrixX2d>();
          obs.push_back(std::move(o));
        }
        std::vector<Eigen::Vector3d> pts;
        for (int i = 0; i < points.rows(); ++i) pts.push_back(points.row(i).transpose());
        const PythonHooks hooks(progress);
        CameraCalibrationResult r;
        {
          py::gil_scoped_release release;
          r = solvers::CalibrateCameras(obs, pts, options, hooks.hooks());
        }
        hooks.RaisePending();
        py::dict out;
        out["names"] = r.names;
        py::list cams;
        for (size_t c = 0; c < r.cameras.size(); ++c) {
          const auto& s = r.stats[c];
          py::dict d;
          d["name"] = r.names[c];
          d["model"] = ModelName(r.cameras[c].type);
          d["camera"] = r.cameras[c];
          d["params"] = r.cameras[c].params;
          d["params_std"] = s.intrinsics_std;
          d["cam_from_cam0"] = Matrix(r.cam_from_cam0[c]);
          d["rotation_std_rad"] = r.rotation_std[c];
          d["translation_std_m"] = r.translation_std[c];
          d["reprojection_rms_px"] = s.reprojection_rms_px;
          d["frames_used"] = s.frames_used;
          d["frames_rejected"] = s.frames_rejected;
          d["corners_used"] = s.corners_used;
          d["corners_rejected"] = s.corners_rejected;
          d["coverage"] = s.coverage;
          cams.append(d);
        }
        out["cameras"] = cams;
        out["covariance"] = r.covariance;
        out["scaled_rcond"] = r.scaled_rcond;
        out["residual_sigma_px"] = r.residual_sigma_px;
        out["frame_t_ns"] = ToArray(r.frame_t_ns);
        out["frame_used"] = ToBoolArray(r.frame_used);
        py::list poses;
        for (const auto& p : r.cam0_from_target) poses.append(Matrix(p));
        out["cam0_from_target"] = poses;
        out["obs_camera"] = ToArray(r.obs_camera);
        out["obs_t_ns"] = ToArray(r.obs_t_ns);
        out["obs_corner_id"] = ToArray(r.obs_corner_id);
        out["obs_uv"] = r.obs_uv;
        out["obs_residual"] = r.obs_residual;
        out["obs_inlier"] = ToBoolArray(r.obs_inlier);
        out["solver_iterations"] = r.solver_iterations;
        out["solve_seconds"] = r.solve_seconds;
        out["stage_seconds"] = r.stage_seconds;
        out["problems"] = r.trust.problems;
        out["warnings"] = r.trust.warnings;
        out["brief_report"] = r.BriefReport();
        return out;
      },
      py::arg("cameras"), py::arg("target_points"), py::arg("options") = CameraCalibrationOptions(),
      py::arg("progress") = py::none(),
      "Joint calibration of a camera rig from target corners (calib/solvers/camera_calibration.h).\n"
      "cameras: list of dict(name, width, height, t_ns int64[N], corner_id int[N], uv float[N, 2]);\n"
      "target_points: float[M, 3], row = corner id. Returns a dict (see eurocalib.camera_calibration).\n"
      "Raises ValueError on malformed input; a result that cannot be trusted has non-empty 'problems'.\n"
      "progress: optional callable, called with the GIL and a dict {stage, stage_index, num_stages,\n"
      "iteration, max_iterations, cost}. Ctrl-C raises KeyboardInterrupt.");
}

}  // namespace eurocalib::python
