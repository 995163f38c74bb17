// eurocalib._core camera: camera models (vectorised projection), the planar target pose
// (calib/solvers/pose_init.h) and the joint camera calibration of
// calib/solvers/camera_calibration.h. Arrays in and out are numpy; the calibration result is
// bound once as classes and returned as plain dicts (PropertiesDict).
#include <Python.h>
#include <pybind11/eigen.h>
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

using solvers::CalibratedCamera;
using solvers::CameraCalibrationOptions;
using solvers::CameraCalibrationResult;
using solvers::CameraObservations;
using Points2 = Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor>;
using Points3 = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

py::array_t<bool> ToBoolArray(const std::vector<bool>& v) {
  py::array_t<bool> a(static_cast<py::ssize_t>(v.size()));
  for (size_t i = 0; i < v.size(); ++i) a.mutable_data()[i] = v[i];
  return a;
}

// Applies `map` (a point -> bool(point, out)) to every row: (out float[N, M], valid bool[N]),
// NaN where invalid.
template <int In, int Out, typename Map>
py::tuple MapRows(const Eigen::Matrix<double, Eigen::Dynamic, In, Eigen::RowMajor>& in, Map map) {
  Eigen::Matrix<double, Eigen::Dynamic, Out> out(in.rows(), Out);
  std::vector<bool> ok(in.rows());
  for (int i = 0; i < in.rows(); ++i) {
    Eigen::Matrix<double, Out, 1> p;
    ok[i] = map(in.row(i).transpose(), &p);
    if (!ok[i]) p.setConstant(NAN);
    out.row(i) = p.transpose();
  }
  return py::make_tuple(out, ToBoolArray(ok));
}

void BindCameraModel(py::module_& m) {
  py::class_<CameraModel>(
      m, "CameraModel",
      "Pinhole camera with radtan or equidistant distortion (calib/camera/camera_model.h).\n"
      "params = [fu, fv, cu, cv, d0, d1, d2, d3]; pixel (0, 0) is the centre of the top-left pixel.")
      .def(py::init([](const std::string& model, int width, int height, const std::vector<double>& params) {
             CameraModel c;
             c.type = CameraModel::TypeFromName(model);
             c.width = width;
             c.height = height;
             c.params = ParamsFromList(params);
             return c;
           }),
           py::arg("model"), py::arg("width"), py::arg("height"), py::arg("params"))
      .def_property_readonly("model", &CameraModel::Name)
      .def_readwrite("width", &CameraModel::width)
      .def_readwrite("height", &CameraModel::height)
      .def_readwrite("params", &CameraModel::params)
      .def(
          "project",
          [](const CameraModel& c, const Points3& points) {
            return MapRows<3, 2>(
                points, [&c](const Eigen::Vector3d& x, Eigen::Vector2d* uv) { return c.Project(x, uv); });
          },
          py::arg("points_in_cam"), "float[N, 3] -> (uv float[N, 2], valid bool[N]); NaN where invalid.")
      .def(
          "unproject",
          [](const CameraModel& c, const Points2& uv) {
            return MapRows<2, 3>(
                uv, [&c](const Eigen::Vector2d& p, Eigen::Vector3d* ray) { return c.Unproject(p, ray); });
          },
          py::arg("uv"), "float[N, 2] -> (rays with z = 1 float[N, 3], valid bool[N]).");
}

void BindPlanarPose(py::module_& m) {
  m.def(
      "estimate_planar_target_pose",
      [](const CameraModel& camera, const Points2& uv, const Points3& points, double max_rms_px,
         double pixel_sigma_px) -> py::object {
        std::vector<Eigen::Vector2d> u;
        std::vector<Eigen::Vector3d> p;
        for (int i = 0; i < uv.rows(); ++i) u.push_back(uv.row(i).transpose());
        for (int i = 0; i < points.rows(); ++i) p.push_back(points.row(i).transpose());
        solvers::PlanarPoseOptions o;
        o.max_rms_px = max_rms_px;
        o.pixel_sigma_px = pixel_sigma_px;
        const auto pose = solvers::EstimatePlanarTargetPose(camera, u, p, o);
        if (!pose) return py::none();
        py::dict d;
        d["cam_from_target"] = pose->cam_from_target.ToMatrix();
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
}

void BindCalibrationOptions(py::module_& m) {
  py::class_<CameraCalibrationOptions>(m, "CameraCalibrationOptions",
                                       "Options of calibrate_cameras (calib/solvers/camera_calibration.h).")
      .def(py::init<>())
      .def_property(
          "model", [](const CameraCalibrationOptions& o) { return CameraModel{o.model}.Name(); },
          [](CameraCalibrationOptions& o, const std::string& s) { o.model = CameraModel::TypeFromName(s); })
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
      .def_readwrite("uncertainty_grid_width", &CameraCalibrationOptions::uncertainty_grid_width)
      .def("check", &CameraCalibrationOptions::Check);
}

py::dict UncertaintyDict(const solvers::ProjectionUncertainty& u) {
  py::dict d;
  d["distance_m"] = u.distance_m;
  d["grid_u"] = u.grid_u;
  d["grid_v"] = u.grid_v;
  d["std_px"] = u.std_px;
  d["median"] = u.median_px;
  d["p95"] = u.p95_px;
  d["max"] = u.max_px;
  return d;
}

void BindCalibrationResult(py::module_& m) {
  using C = CalibratedCamera;
  py::class_<C>(m, "CalibratedCamera", "One camera of a calibrate_cameras result.")
      .def_readonly("name", &C::name)
      .def_property_readonly("model", [](const C& c) { return c.model.Name(); })
      .def_readonly("camera", &C::model)
      .def_property_readonly("params", [](const C& c) { return c.model.params; })
      .def_property_readonly("params_std", [](const C& c) { return c.stats.intrinsics_std; })
      .def_property_readonly("cam_from_cam0", [](const C& c) { return c.cam_from_cam0.ToMatrix(); })
      .def_readonly("rotation_std_rad", &C::rotation_std,
                    "per axis, of phi in cam_from_cam0 = Exp(phi) * estimate")
      .def_readonly("translation_std_m", &C::translation_std, "per axis")
      .def_property_readonly("reprojection_rms_px", [](const C& c) { return c.stats.reprojection_rms_px; })
      .def_property_readonly("frames_used", [](const C& c) { return c.stats.frames_used; })
      .def_property_readonly("frames_rejected", [](const C& c) { return c.stats.frames_rejected; })
      .def_property_readonly("corners_used", [](const C& c) { return c.stats.corners_used; })
      .def_property_readonly("corners_rejected", [](const C& c) { return c.stats.corners_rejected; })
      .def_property_readonly("coverage", [](const C& c) { return c.stats.coverage; })
      .def_property_readonly(
          "projection_uncertainty", [](const C& c) { return UncertaintyDict(c.projection_uncertainty); },
          "dict(distance_m, grid_u (W,), grid_v (H,), std_px (H, W) px, NaN where a grid point does not\n"
          "unproject, median, p95, max px): the 1-sigma projection uncertainty over the imager")
      .def_property_readonly(
          "projection_uncertainty_infinity",
          [](const C& c) { return UncertaintyDict(c.projection_uncertainty_infinity); },
          "the same of points at infinity (distance_m inf)")
      .def_property_readonly(
          "projection_uncertainty_intrinsics_only",
          [](const C& c) { return UncertaintyDict(c.projection_uncertainty_intrinsics_only); },
          "the same of the intrinsics alone (their marginal covariance, rays held in the camera, no\n"
          "rotation fitted; distance_m inf): the counterpart of swapping in other intrinsics");
  using R = CameraCalibrationResult;
  py::class_<R>(m, "CameraCalibrationResult",
                "A calibrate_cameras result (calib/solvers/camera_calibration.h).")
      .def_property_readonly("names",
                             [](const R& r) {
                               std::vector<std::string> names;
                               for (const auto& c : r.cameras) names.push_back(c.name);
                               return names;
                             })
      .def_property_readonly("cameras",
                             [](const R& r) {
                               py::list l;
                               for (const auto& c : r.cameras) l.append(PropertiesDict(py::cast(c)));
                               return l;
                             })
      .def_readonly("covariance", &R::covariance)
      .def_readonly("scaled_rcond", &R::scaled_rcond)
      .def_readonly("residual_sigma_px", &R::residual_sigma_px)
      .def_property_readonly("frame_t_ns", [](const R& r) { return ToArray(r.frame_t_ns); })
      .def_property_readonly("frame_used", [](const R& r) { return ToBoolArray(r.frame_used); })
      .def_property_readonly("cam0_from_target",
                             [](const R& r) {
                               std::vector<Eigen::Matrix4d> poses;
                               for (const auto& p : r.cam0_from_target) poses.push_back(p.ToMatrix());
                               return poses;
                             })
      .def_property_readonly("obs_camera", [](const R& r) { return ToArray(r.obs_camera); })
      .def_property_readonly("obs_t_ns", [](const R& r) { return ToArray(r.obs_t_ns); })
      .def_property_readonly("obs_corner_id", [](const R& r) { return ToArray(r.obs_corner_id); })
      .def_readonly("obs_uv", &R::obs_uv)
      .def_readonly("obs_residual", &R::obs_residual)
      .def_property_readonly("obs_inlier", [](const R& r) { return ToBoolArray(r.obs_inlier); })
      .def_readonly("solver_iterations", &R::solver_iterations)
      .def_readonly("solve_seconds", &R::solve_seconds)
      .def_readonly("stage_seconds", &R::stage_seconds)
      .def_property_readonly("problems", [](const R& r) { return r.trust.problems; })
      .def_property_readonly("warnings", [](const R& r) { return r.trust.warnings; })
      .def_property_readonly("brief_report", &R::BriefReport);
}

std::vector<CameraObservations> ObservationsFromDicts(const std::vector<py::dict>& cameras) {
  std::vector<CameraObservations> obs;
  for (const py::dict& d : cameras) {
    CameraObservations o;
    o.name = d["name"].cast<std::string>();
    o.width = d["width"].cast<int>();
    o.height = d["height"].cast<int>();
    o.detections.t_ns = FromArray<std::int64_t>(d["t_ns"].cast<I64Array>());
    o.detections.corner_id = FromArray<int>(d["corner_id"].cast<IntArray>());
    o.detections.uv = d["uv"].cast<Eigen::MatrixX2d>();
    obs.push_back(std::move(o));
  }
  return obs;
}

void BindCalibrateCameras(py::module_& m) {
  m.def(
      "calibrate_cameras",
      [](const std::vector<py::dict>& cameras, const Points3& points, const CameraCalibrationOptions& options,
         const py::object& progress) {
        const std::vector<CameraObservations> obs = ObservationsFromDicts(cameras);
        std::vector<Eigen::Vector3d> pts;
        for (int i = 0; i < points.rows(); ++i) pts.push_back(points.row(i).transpose());
        PythonHooks hooks(progress);
        return PropertiesDict(
            py::cast(hooks.Run([&] { return solvers::CalibrateCameras(obs, pts, options, hooks.hooks()); })));
      },
      py::arg("cameras"), py::arg("target_points"), py::arg("options") = CameraCalibrationOptions(),
      py::arg("progress") = py::none(),
      "Joint calibration of a camera rig from target corners (calib/solvers/camera_calibration.h).\n"
      "cameras: list of dict(name, width, height, t_ns int64[N], corner_id int[N], uv float[N, 2]);\n"
      "target_points: float[M, 3], row = corner id. Returns a dict with the fields of\n"
      "CameraCalibrationResult (cameras: dicts of CalibratedCamera; see eurocalib.camera_calibration).\n"
      "Raises ValueError on malformed input; a result that cannot be trusted has non-empty 'problems'.\n"
      "progress: optional callable, called with the GIL and a dict {stage, stage_index, num_stages,\n"
      "iteration, max_iterations, cost}. Ctrl-C raises KeyboardInterrupt.");
}

}  // namespace

void BindCamera(py::module_& m) {
  BindCameraModel(m);
  BindPlanarPose(m);
  BindCalibrationOptions(m);
  BindCalibrationResult(m);
  BindCalibrateCameras(m);
}

}  // namespace eurocalib::python
