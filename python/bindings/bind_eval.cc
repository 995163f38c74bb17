// eurocalib._core eval: comparing calibrations (projection difference between camera models).
#include <array>
#include <stdexcept>
#include <string>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/camera/camera_model.h"
#include "calib/eval/projection_diff.h"
#include "python/bindings/bindings.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

// A CameraModel from plain values, so this binding does not depend on how (or whether) the
// camera module binds its class: model "pinhole-radtan" | "pinhole-equi", params [fu fv cu cv d0..d3].
CameraModel MakeModel(const std::string& model, const std::vector<double>& params,
                      const std::array<int, 2>& resolution) {
  CameraModel m;
  if (model == "pinhole-radtan") {
    m.type = CameraModelType::kPinholeRadtan;
  } else if (model == "pinhole-equi") {
    m.type = CameraModelType::kPinholeEqui;
  } else {
    throw std::invalid_argument("camera model '" + model + "' (expected pinhole-radtan or pinhole-equi)");
  }
  if (params.size() != kNumCameraParams) {
    throw std::invalid_argument("camera params: " + std::to_string(params.size()) +
                                " values (expected 8: fu fv cu cv d0 d1 d2 d3)");
  }
  std::copy(params.begin(), params.end(), m.params.begin());
  m.width = resolution[0];
  m.height = resolution[1];
  return m;
}

}  // namespace

void BindEval(py::module_& m) {
  m.def(
      "projection_difference",
      [](const std::string& model_a, const std::vector<double>& params_a, const std::array<int, 2>& resolution_a,
         const std::string& model_b, const std::vector<double>& params_b, const std::array<int, 2>& resolution_b,
         bool fit_rotation, int grid_width) {
        const CameraModel a = MakeModel(model_a, params_a, resolution_a);
        const CameraModel b = MakeModel(model_b, params_b, resolution_b);
        eval::ProjectionDiffOptions o;
        o.fit_rotation = fit_rotation;
        o.grid_width = grid_width;
        eval::ProjectionDiffResult r;
        {
          py::gil_scoped_release release;  // a 60x39 grid takes milliseconds; no Ctrl-C polling needed
          r = eval::ProjectionDifference(a, b, o);
        }
        const Eigen::Quaterniond& q = r.b_from_a;
        py::dict d;
        d["grid_u"] = r.grid_u;
        d["grid_v"] = r.grid_v;
        d["diff_px"] = r.diff_px;
        d["b_from_a_wxyz"] = std::vector<double>{q.w(), q.x(), q.y(), q.z()};
        d["fitted_rotation_deg"] = r.fitted_rotation_deg;
        d["num_valid"] = r.num_valid;
        d["num_points"] = r.num_points;
        d["median"] = r.median_px;
        d["p95"] = r.p95_px;
        d["max"] = r.max_px;
        d["rms"] = r.rms_px;
        return d;
      },
      py::arg("model_a"), py::arg("params_a"), py::arg("resolution_a"), py::arg("model_b"),
      py::arg("params_b"), py::arg("resolution_b"), py::arg("fit_rotation") = false,
      py::arg("grid_width") = 60,
      R"doc(Projection difference of camera b against camera a over a's imager (calib/eval/projection_diff.h).

model_*: "pinhole-radtan" | "pinhole-equi"; params_*: [fu, fv, cu, cv, d0, d1, d2, d3];
resolution_*: [width, height]. fit_rotation: fit the rotation implied by the intrinsics (points
at infinity) before differencing. Returns a dict: grid_u (W,), grid_v (H,), diff_px (H, W) with
NaN where a model cannot (un)project, median, p95, max, rms [px], b_from_a_wxyz,
fitted_rotation_deg, num_valid, num_points. Raises ValueError on bad input.)doc");
}

}  // namespace eurocalib::python
