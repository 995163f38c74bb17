// eurocalib._core io: dataset files as plain objects and numpy arrays.
#include <cstring>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "calib/core/gaps.h"
#include "calib/io/csv.h"
#include "calib/io/dataset.h"
#include "calib/io/ply.h"
#include "calib/io/sensor_yaml.h"
#include "calib/io/target_yaml.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {
namespace {

using namespace eurocalib::io;

CsvKind KindFromName(const std::string& name) {
  for (const CsvLayout& l : AllLayouts()) {
    if (l.name == name) return l.kind;
  }
  throw std::invalid_argument("unknown CSV kind '" + name +
                              "' (expected camera, imu, position, pose, groundtruth, detections)");
}

// Problems collected by a sink, as (severity, path, line, message, expected) tuples.
py::list IssueTuples(const IssueSink& sink) {
  py::list out;
  for (const Issue& i : sink.issues()) {
    out.append(py::make_tuple(i.severity == Severity::kError ? "error" : "warning", i.path, i.line, i.message,
                              i.expected));
  }
  return out;
}

void BindErrors() {
  // FormatError reaches Python as eurocalib.errors.InputError (CLI exit status 1), FileError as OSError.
  static py::object input_error = py::module_::import("eurocalib.errors").attr("InputError");
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const FormatError& e) {
      PyErr_SetString(input_error.ptr(), e.what());
    } catch (const FileError& e) {  // OSError(errno, strerror, path): the CLI names the file, no traceback
      PyErr_SetObject(PyExc_OSError,
                      py::make_tuple(e.error_number(), std::strerror(e.error_number()), e.path()).ptr());
    }
  });
}

void BindSensorYaml(py::module_& m) {
  py::class_<ImuNoise>(m, "ImuNoise")
      .def(py::init<>())
      .def_readwrite("gyroscope_noise_density", &ImuNoise::gyroscope_noise_density)
      .def_readwrite("gyroscope_random_walk", &ImuNoise::gyroscope_random_walk)
      .def_readwrite("accelerometer_noise_density", &ImuNoise::accelerometer_noise_density)
      .def_readwrite("accelerometer_random_walk", &ImuNoise::accelerometer_random_walk);

  py::class_<SensorYaml>(m, "SensorYaml", "Contents of one sensor.yaml (data_specs/sensor_yaml.md).")
      .def(py::init<>())
      .def_readwrite("sensor_type", &SensorYaml::sensor_type)
      .def_readwrite("comment", &SensorYaml::comment)
      .def_readwrite("T_BS", &SensorYaml::T_BS, "4x4 body_from_sensor as written in the file")
      .def_readwrite("rate_hz", &SensorYaml::rate_hz)
      .def_readwrite("resolution", &SensorYaml::resolution)
      .def_readwrite("camera_model", &SensorYaml::camera_model)
      .def_readwrite("intrinsics", &SensorYaml::intrinsics)
      .def_readwrite("distortion_model", &SensorYaml::distortion_model)
      .def_readwrite("distortion_coefficients", &SensorYaml::distortion_coefficients)
      .def_readwrite("imu_noise", &SensorYaml::imu_noise)
      .def_readwrite("time_offset_s", &SensorYaml::time_offset_s)
      .def_readwrite("extra", &SensorYaml::extra, "other keys: list of (key, YAML flow text)");

  m.def(
      "read_sensor_yaml", [](const std::string& p) { return ReadSensorYaml(p); }, py::arg("path"));
  m.def("write_sensor_yaml", &WriteSensorYaml, py::arg("path"), py::arg("sensor"));
  m.def("format_sensor_yaml", &FormatSensorYaml, py::arg("sensor"));

  // Validation entry point: every problem of a sensor.yaml as (severity, path, line, message, expected).
  m.def(
      "check_sensor_yaml",
      [](const std::string& path) {
        IssueSink sink;
        try {
          ReadSensorYaml(path, &sink);
        } catch (const FormatError& e) {
          sink.Add(Severity::kError, e.path(), e.line(), e.message(), e.expected());
        }
        sink.Flush();
        return IssueTuples(sink);
      },
      py::arg("path"));
}

void BindCsv(py::module_& m) {
  m.def(
      "csv_header", [](const std::string& kind) { return Layout(KindFromName(kind)).columns; },
      py::arg("kind"), "Column names (with units) of a CSV kind, timestamp first.");

  m.def(
      "read_timed_table",
      [](const std::string& path, const std::string& kind, bool collect_issues) {
        IssueSink sink;
        TimedTable t;
        {
          py::gil_scoped_release release;
          t = ReadTimedTable(path, KindFromName(kind), collect_issues ? &sink : nullptr);
        }
        sink.Flush();
        py::dict d;
        d["t_ns"] = ToArray(t.t_ns);
        d["values"] = py::array_t<double>(py::cast(t.values));
        d["line"] = ToArray(t.line);
        d["issues"] = IssueTuples(sink);
        return d;
      },
      py::arg("path"), py::arg("kind"), py::arg("collect_issues") = false,
      "Read a numeric data.csv: dict(t_ns=int64[N], values=float[N, K], line=int[N], issues=[...]).\n"
      "kind: imu | position | pose | groundtruth | detections. Without collect_issues, the first\n"
      "problem raises InputError naming file and line.");
  m.def(
      "write_timed_table",
      [](const std::string& path, const std::string& kind, const I64Array& t_ns,
         const Eigen::MatrixXd& values) {
        WriteTimedTable(path, KindFromName(kind), FromArray(t_ns), values);
      },
      py::arg("path"), py::arg("kind"), py::arg("t_ns"), py::arg("values"));

  m.def(
      "read_camera_csv",
      [](const std::string& path, bool collect_issues) {
        IssueSink sink;
        CameraList c = ReadCameraCsv(path, collect_issues ? &sink : nullptr);
        sink.Flush();
        py::dict d;
        d["t_ns"] = ToArray(c.t_ns);
        d["filename"] = c.filename;
        d["line"] = ToArray(c.line);
        d["issues"] = IssueTuples(sink);
        return d;
      },
      py::arg("path"), py::arg("collect_issues") = false);
  m.def(
      "write_camera_csv",
      [](const std::string& path, const I64Array& t_ns, const std::vector<std::string>& filename) {
        CameraList c;
        c.t_ns = FromArray(t_ns);
        c.filename = filename;
        WriteCameraCsv(path, c);
      },
      py::arg("path"), py::arg("t_ns"), py::arg("filename"));
}

void BindDetections(py::module_& m) {
  m.def(
      "read_detections_csv",
      [](const std::string& path) {
        Detections det;
        {
          py::gil_scoped_release release;
          det = ReadDetectionsCsv(path);
        }
        py::dict d;
        d["t_ns"] = ToArray(det.t_ns);
        d["corner_id"] = ToArray(det.corner_id);
        d["uv"] = py::array_t<double>(py::cast(Eigen::MatrixXd(det.uv)));
        return d;
      },
      py::arg("path"), "dict(t_ns=int64[N], corner_id=int32[N], uv=float[N, 2]) sorted by (t, id).");
  m.def(
      "write_detections_csv",
      [](const std::string& path, const I64Array& t_ns, const IntArray& corner_id,
         const Eigen::MatrixX2d& uv) {
        Detections d;
        d.t_ns = FromArray(t_ns);
        d.corner_id = FromArray(corner_id);
        d.uv = uv;
        WriteDetectionsCsv(path, d);
      },
      py::arg("path"), py::arg("t_ns"), py::arg("corner_id"), py::arg("uv"));
}

void BindPlyAndTarget(py::module_& m) {
  py::class_<PointCloud>(m, "PointCloud")
      .def(py::init<>())
      .def_readwrite("property_names", &PointCloud::property_names)
      .def_readwrite("vertices", &PointCloud::vertices)
      .def_readwrite("comments", &PointCloud::comments);
  m.def(
      "find_gaps",
      [](const I64Array& t_ns) {
        const std::vector<TimestampNs> t = FromArray<std::int64_t>(t_ns);
        std::vector<std::size_t> index;
        for (const Gap& g : FindGaps(t)) index.push_back(g.index);
        return py::dict(py::arg("index") = index, py::arg("median_period_s") = MedianPeriod(t),
                        py::arg("threshold_s") = GapThreshold(MedianPeriod(t)));
      },
      py::arg("t_ns"),
      "Gaps of a stream (calib/core/gaps.h): dict(index = rows i with t[i+1] - t[i] > threshold_s,\n"
      "median_period_s, threshold_s = max(5 median periods, 20 ms)).");
  m.def("read_ply", &ReadPly, py::arg("path"));
  m.def("write_ply", &WritePly, py::arg("path"), py::arg("cloud"));

  py::class_<TargetConfig> target(m, "TargetConfig", "A Kalibr target (data_specs/target_yaml.md).");
  py::enum_<TargetConfig::Type>(target, "Type")
      .value("aprilgrid", TargetConfig::Type::kAprilGrid)
      .value("checkerboard", TargetConfig::Type::kCheckerboard);
  target.def(py::init<>())
      .def_readwrite("type", &TargetConfig::type)
      .def_readwrite("tag_cols", &TargetConfig::tag_cols)
      .def_readwrite("tag_rows", &TargetConfig::tag_rows)
      .def_readwrite("tag_size", &TargetConfig::tag_size)
      .def_readwrite("tag_spacing", &TargetConfig::tag_spacing)
      .def_readwrite("target_cols", &TargetConfig::target_cols)
      .def_readwrite("target_rows", &TargetConfig::target_rows)
      .def_readwrite("row_spacing_m", &TargetConfig::row_spacing_m)
      .def_readwrite("col_spacing_m", &TargetConfig::col_spacing_m)
      .def("num_points", &TargetConfig::NumPoints)
      .def("num_tags", &TargetConfig::NumTags)
      .def("tag_corner_ids", &TargetConfig::TagCornerIds)
      .def(
          "points",
          [](const TargetConfig& t) {
            Eigen::MatrixX3d p(t.NumPoints(), 3);
            for (int i = 0; i < t.NumPoints(); ++i) p.row(i) = t.Point(i);
            return p;
          },
          "float[num_points, 3]: point id -> position in the target frame (m).")
      .def("check", &TargetConfig::Check);
  m.def("read_target_yaml", &ReadTargetYaml, py::arg("path"));
  m.def("write_target_yaml", &WriteTargetYaml, py::arg("path"), py::arg("target"));
}

}  // namespace

void BindIo(py::module_& m) {
  BindErrors();
  BindSensorYaml(m);
  BindCsv(m);
  BindDetections(m);
  BindPlyAndTarget(m);
}

}  // namespace eurocalib::python
