// eurocalib._core targets: AprilGrid and checkerboard detection, one frame or a whole stream.
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/targets/aprilgrid_detector.h"
#include "calib/targets/checkerboard_detector.h"
#include "calib/targets/coverage_image.h"
#include "calib/targets/sequence.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using namespace eurocalib::targets;

using GreyArray = py::array_t<std::uint8_t, py::array::c_style | py::array::forcecast>;
using Stamps = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

GreyView ViewOf(const GreyArray& a) {
  if (a.ndim() != 2)
    throw std::invalid_argument("image must be a 2-D uint8 array (grey), got " + std::to_string(a.ndim()) +
                                " dimensions");
  return {a.data(), static_cast<int>(a.shape(1)), static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1))};
}

py::dict StatsDict(const DetectionStats& s) {
  return py::dict(
      py::arg("tags_first_pass") = s.tags_first_pass, py::arg("tags_second_pass") = s.tags_second_pass,
      py::arg("ids_outside_grid") = s.ids_outside_grid, py::arg("duplicate_ids") = s.duplicate_ids,
      py::arg("tags_at_border") = s.tags_at_border, py::arg("tags_inconsistent") = s.tags_inconsistent,
      py::arg("corners_moved_too_far") = s.corners_moved_too_far,
      py::arg("corners_not_junction") = s.corners_not_junction,
      py::arg("finer_decimation_reruns") = s.finer_decimation_reruns,
      py::arg("max_filter_reruns") = s.max_filter_reruns);
}

py::dict FrameDict(const FrameDetection& f) {
  py::dict d;
  d["status"] = FrameStatusName(f.status);
  d["message"] = f.message;
  d["num_tags"] = f.num_tags;
  py::array_t<double> uv({static_cast<py::ssize_t>(f.corners.size()), static_cast<py::ssize_t>(2)});
  auto w = uv.mutable_unchecked<2>();
  for (size_t i = 0; i < f.corners.size(); ++i) {
    w(i, 0) = f.corners[i].x();
    w(i, 1) = f.corners[i].y();
  }
  d["corner_id"] = ToArray(f.corner_ids);
  d["uv"] = uv;
  d["stats"] = StatsDict(f.stats);
  return d;
}

// One frame through a detector of either kind, without the GIL.
template <typename Detector>
py::dict DetectFrame(Detector& detector, const GreyArray& image) {
  const GreyView v = ViewOf(image);
  FrameDetection f;
  {
    py::gil_scoped_release release;
    f = detector.Detect(v);
  }
  return FrameDict(f);
}

py::dict SequenceDict(const SequenceResult& r) {
  py::dict out;
  out["t_ns"] = ToArray(r.detections.t_ns);
  out["corner_id"] = ToArray(r.detections.corner_id);
  out["uv"] = py::array_t<double>(py::cast(Eigen::MatrixXd(r.detections.uv)));
  py::list frames;
  for (const FrameReport& f : r.frames) {
    frames.append(py::dict(py::arg("t_ns") = f.t_ns, py::arg("path") = f.path,
                           py::arg("status") = FrameStatusName(f.status), py::arg("message") = f.message,
                           py::arg("num_tags") = f.num_tags, py::arg("num_corners") = f.num_corners,
                           py::arg("width") = f.width, py::arg("height") = f.height,
                           py::arg("seconds") = f.seconds, py::arg("stats") = StatsDict(f.stats)));
  }
  out["frames"] = frames;
  out["wall_seconds"] = r.wall_seconds;
  out["jobs"] = r.jobs;
  return out;
}

// Detection runs without the GIL; the progress callback and Ctrl-C come back with it and cancel
// the run (its workers joined) with the pending error, KeyboardInterrupt for Ctrl-C.
py::dict DetectSequencePy(const std::vector<std::string>& paths, const Stamps& t_ns,
                          const io::TargetConfig& target, const SequenceOptions& options,
                          py::object progress) {
  const std::vector<TimestampNs> t = FromArray<std::int64_t>(t_ns);
  PythonHooks hooks(std::move(progress));
  return SequenceDict(
      hooks.Run([&] { return DetectSequence(paths, t, target, options, hooks.Counter<int>()); }));
}

void BindDetectorOptions(py::module_& m) {
  py::class_<AprilGridOptions>(m, "AprilGridOptions",
                               "Options of the AprilGrid detector (calib/targets/aprilgrid_detector.h).")
      .def(py::init<>())
      .def_readwrite("max_filter", &AprilGridOptions::max_filter)
      .def_readwrite("predict_missing", &AprilGridOptions::predict_missing)
      .def_readwrite("quad_decimate", &AprilGridOptions::quad_decimate)
      .def_readwrite("full_resolution_below_px", &AprilGridOptions::full_resolution_below_px)
      .def_readwrite("min_seed_tags", &AprilGridOptions::min_seed_tags)
      .def_readwrite("max_hamming", &AprilGridOptions::max_hamming)
      .def_readwrite("max_bit_errors_predicted", &AprilGridOptions::max_bit_errors_predicted)
      .def_readwrite("min_tags", &AprilGridOptions::min_tags)
      .def_readwrite("border_margin_px", &AprilGridOptions::border_margin_px)
      .def_readwrite("max_refine_shift_px", &AprilGridOptions::max_refine_shift_px)
      .def_readwrite("max_refine_shift_bits", &AprilGridOptions::max_refine_shift_bits)
      .def_readwrite("max_neighbour_error", &AprilGridOptions::max_neighbour_error)
      .def_readwrite("min_tag_px", &AprilGridOptions::min_tag_px)
      .def_readwrite("flat_contrast_fraction", &AprilGridOptions::flat_contrast_fraction)
      .def("check", &AprilGridOptions::Check);
  py::class_<CheckerboardOptions>(m, "CheckerboardOptions", "Options of the checkerboard detector.")
      .def(py::init<>())
      .def_readwrite("window_fraction", &CheckerboardOptions::window_fraction)
      .def_readwrite("max_window_px", &CheckerboardOptions::max_window_px)
      .def_readwrite("allow_ambiguous", &CheckerboardOptions::allow_ambiguous)
      .def_readwrite("sector_fallback", &CheckerboardOptions::sector_fallback)
      .def_readwrite("max_refine_shift_fraction", &CheckerboardOptions::max_refine_shift_fraction)
      .def("check", &CheckerboardOptions::Check);
  py::class_<SequenceOptions>(m, "DetectOptions", "Options of a detection run over a camera stream.")
      .def(py::init<>())
      .def_readwrite("jobs", &SequenceOptions::jobs)
      .def_readwrite("aprilgrid", &SequenceOptions::aprilgrid)
      .def_readwrite("checkerboard", &SequenceOptions::checkerboard)
      .def("check", &SequenceOptions::Check);
}

void BindDetectors(py::module_& m) {
  py::class_<AprilGridDetector>(m, "AprilGridDetector", "AprilGrid detector for one thread.")
      .def(py::init<const io::TargetConfig&, const AprilGridOptions&>(), py::arg("target"),
           py::arg("options") = AprilGridOptions())
      .def("detect", &DetectFrame<AprilGridDetector>, py::arg("image"),
           "dict(status, message, num_tags, corner_id=int32[N], uv=float[N, 2], stats) for a uint8 grey "
           "image.")
      .def(
          "detect_raw_tags",
          [](AprilGridDetector& d, const GreyArray& image) {
            const GreyView v = ViewOf(image);
            py::gil_scoped_release release;
            return d.DetectRawTagsOnly(v);
          },
          py::arg("image"),
          "Raw AprilTag 3 (2-bit-border family, full resolution, no refinement): number of grid tags.")
      .def_property_readonly("min_tags", &AprilGridDetector::min_tags);

  py::class_<CheckerboardDetector>(m, "CheckerboardDetector", "Checkerboard detector for one thread.")
      .def(py::init<const io::TargetConfig&, const CheckerboardOptions&>(), py::arg("target"),
           py::arg("options") = CheckerboardOptions())
      .def("detect", &DetectFrame<CheckerboardDetector>, py::arg("image"),
           "dict(status, message, num_tags, corner_id=int32[N], uv=float[N, 2], stats) for a uint8 grey "
           "image.");
  m.def("checkerboard_orientation_resolvable", &CheckerboardOrientationResolvable, py::arg("target"));
}

py::array_t<std::uint8_t> LoadGreyImagePy(const std::string& path) {
  GreyImage im;
  const LoadResult r = LoadGreyImage(path, &im);
  if (r.status != LoadStatus::kOk) {
    static py::object input_error = py::module_::import("eurocalib.errors").attr("InputError");
    PyErr_SetString(input_error.ptr(), r.message.c_str());
    throw py::error_already_set();
  }
  py::array_t<std::uint8_t> a({im.height, im.width});
  std::copy(im.pixels.begin(), im.pixels.end(), a.mutable_data());
  return a;
}

}  // namespace

void BindTargets(py::module_& m) {
  BindDetectorOptions(m);
  BindDetectors(m);
  m.def("load_grey_image", &LoadGreyImagePy, py::arg("path"),
        "An image file as the detectors see it: uint8[H, W] grey (colour and 16-bit converted as in\n"
        "calib/targets/image.h), read without libpng printing to stderr. InputError naming the file.");
  m.def(
      "draw_coverage_png",
      [](const Eigen::MatrixXd& counts, const Eigen::MatrixXi& cells, int width, int height,
         const std::string& title, const std::string& subtitle) {
        const std::vector<std::uint8_t> png = DrawCoveragePng(counts, cells, width, height, title, subtitle);
        return py::bytes(reinterpret_cast<const char*>(png.data()), png.size());
      },
      py::arg("counts"), py::arg("cells"), py::arg("width"), py::arg("height"), py::arg("title"),
      py::arg("subtitle"),
      "PNG bytes of detect's coverage picture (calib/targets/coverage_image.h): counts float[rows, cols] of\n"
      "corners per bin (0 x 0 when none), cells int[g, g] of corners per grid cell.");
  m.def(
      "detect_sequence", &DetectSequencePy, py::arg("paths"), py::arg("t_ns"), py::arg("target"),
      py::arg("options") = SequenceOptions(), py::arg("progress") = py::none(),
      "Detect the target in every image (in parallel, results in input order). Returns dict(t_ns, corner_id, "
      "uv: the detections.csv rows; frames: one dict per image; wall_seconds; jobs). Missing or unreadable "
      "images are frames with that status. progress(done, total) is optional; Ctrl-C raises "
      "KeyboardInterrupt.");
}

}  // namespace eurocalib::python
