// eurocalib._core eval: comparing calibrations (projection difference between camera models).
// The result is bound once as a class and returned as a plain dict (PropertiesDict).
#include <array>
#include <optional>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/camera/camera_model.h"
#include "calib/core/constants.h"
#include "calib/eval/projection_diff.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

// A CameraModel from plain values, so that compare needs no CameraModel objects: model
// "pinhole-radtan" | "pinhole-equi", params [fu fv cu cv d0..d3], resolution [width, height].
CameraModel MakeModel(const std::string& model, const std::vector<double>& params,
                      const std::array<int, 2>& resolution) {
  CameraModel m;
  m.type = CameraModel::TypeFromName(model);
  m.params = ParamsFromList(params);
  m.width = resolution[0];
  m.height = resolution[1];
  return m;
}

void BindOptions(py::module_& m) {
  using O = eval::ProjectionDiffOptions;
  py::class_<O>(m, "ProjectionDiffOptions",
                "Options of the projection difference (calib/eval/projection_diff.h).")
      .def(py::init<>())
      .def_readwrite("grid_width", &O::grid_width)
      .def_readwrite("fit_rotation", &O::fit_rotation)
      .def_readwrite("max_iterations", &O::max_iterations)
      .def("check", &O::Check);
}

void BindResult(py::module_& m) {
  using R = eval::ProjectionDiffResult;
  py::class_<R>(m, "ProjectionDiffResult", "A projection difference (calib/eval/projection_diff.h).")
      .def_readonly("grid_u", &R::grid_u)
      .def_readonly("grid_v", &R::grid_v)
      .def_readonly("diff_px", &R::diff_px)
      .def_property_readonly("b_from_a_wxyz",
                             [](const R& r) {
                               const Eigen::Quaterniond& q = r.b_from_a;
                               return std::vector<double>{q.w(), q.x(), q.y(), q.z()};
                             })
      // compare's report reads degrees.
      .def_property_readonly("fitted_rotation_deg", [](const R& r) { return r.fitted_rotation * kDegPerRad; })
      .def_readonly("num_valid", &R::num_valid)
      .def_readonly("num_points", &R::num_points)
      .def_readonly("median", &R::median_px)
      .def_readonly("p95", &R::p95_px)
      .def_readonly("max", &R::max_px)
      .def_readonly("rms", &R::rms_px);
}

}  // namespace

void BindEval(py::module_& m) {
  BindOptions(m);
  BindResult(m);
  m.def(
      "projection_difference",
      [](const std::string& model_a, const std::vector<double>& params_a,
         const std::array<int, 2>& resolution_a, const std::string& model_b,
         const std::vector<double>& params_b, const std::array<int, 2>& resolution_b, bool fit_rotation,
         std::optional<int> grid_width) {
        const CameraModel a = MakeModel(model_a, params_a, resolution_a);
        const CameraModel b = MakeModel(model_b, params_b, resolution_b);
        eval::ProjectionDiffOptions o;  // grid_width None: its default
        o.fit_rotation = fit_rotation;
        if (grid_width) o.grid_width = *grid_width;
        eval::ProjectionDiffResult r;
        {
          py::gil_scoped_release release;  // a 60x39 grid takes milliseconds; no Ctrl-C polling needed
          r = eval::ProjectionDifference(a, b, o);
        }
        return PropertiesDict(py::cast(std::move(r)));
      },
      py::arg("model_a"), py::arg("params_a"), py::arg("resolution_a"), py::arg("model_b"),
      py::arg("params_b"), py::arg("resolution_b"), py::arg("fit_rotation") = false,
      py::arg("grid_width") = py::none(),
      R"doc(Projection difference of camera b against camera a over a's imager (calib/eval/projection_diff.h).

model_*: "pinhole-radtan" | "pinhole-equi"; params_*: [fu, fv, cu, cv, d0, d1, d2, d3];
resolution_*: [width, height]. fit_rotation: fit the rotation implied by the intrinsics (points
at infinity) before differencing; grid_width: None for ProjectionDiffOptions' default. Returns a dict: grid_u (W,), grid_v (H,), diff_px (H, W) with
NaN where a model cannot (un)project, median, p95, max, rms [px], b_from_a_wxyz,
fitted_rotation_deg, num_valid, num_points. Raises ValueError on bad input.)doc");
}

}  // namespace eurocalib::python
