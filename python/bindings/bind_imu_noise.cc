// eurocalib._core: Allan deviation and the static IMU log behind `eurocalib imu-noise`
// (calib/imu/allan.h), and the imu_static synthetic recording (calib/synthetic/imu_static.h).
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include "calib/imu/allan.h"
#include "calib/synthetic/imu_static.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {

namespace {

py::dict AllanDict(const imu::AllanDeviation& a) {
  py::dict d;
  d["cluster_size"] = ToArray(a.cluster_size);
  d["tau_s"] = ToArray(a.tau_s);
  d["num_clusters"] = ToArray(a.num_clusters);
  d["adev"] = a.adev;
  d["adev_std"] = a.adev_std;
  return d;
}

py::dict RunDict(const imu::ExtremeRun& r) {
  py::dict d;
  d["value"] = r.value;
  d["length"] = r.length;
  d["line"] = r.line;
  return d;
}

}  // namespace

void BindImuNoise(py::module_& m) {
  m.def(
      "allan_deviation",
      [](const Eigen::MatrixXd& samples, double dt_s, const std::vector<std::int64_t>& cluster_sizes,
         int num_threads) {
        imu::AllanDeviation a;
        {
          py::gil_scoped_release release;
          a = imu::OverlappingAllanDeviation(samples, dt_s, cluster_sizes, num_threads);
        }
        return AllanDict(a);
      },
      py::arg("samples"), py::arg("dt_s"), py::arg("cluster_sizes"), py::arg("num_threads") = 1,
      "Overlapping Allan deviation of samples (rows) per column at the cluster sizes: dict of cluster_size,\n"
      "tau_s, num_clusters, adev (taus x columns), adev_std (adev / sqrt(2 (K - 1))).");

  py::class_<imu::ImuLogOptions>(m, "ImuLogOptions", "Options of imu_analyse_log (calib/imu/allan.h).")
      .def(py::init<>())
      .def_readwrite("taus_per_decade", &imu::ImuLogOptions::taus_per_decade)
      .def_readwrite("min_clusters", &imu::ImuLogOptions::min_clusters)
      .def_readwrite("block_s", &imu::ImuLogOptions::block_s)
      .def_readwrite("gap_factor", &imu::ImuLogOptions::gap_factor)
      .def_readwrite("num_threads", &imu::ImuLogOptions::num_threads)
      .def("check", &imu::ImuLogOptions::Check);

  m.def(
      "imu_analyse_log",
      [](const std::string& path, const imu::ImuLogOptions& o) {
        PythonHooks hooks;
        const auto r = hooks.Run([&] { return imu::AnalyseImuLog(path, o, hooks.Poll()); });
        py::dict d;
        d["path"] = r.path;
        d["num_samples"] = r.num_samples;
        d["first_ns"] = r.first_ns;
        d["last_ns"] = r.last_ns;
        d["nominal_period_ns"] = r.nominal_period_ns;
        d["period_s"] = r.period_s;
        py::list gaps;
        for (const auto& g : r.gaps) {
          py::dict x;
          x["line"] = g.line;
          x["t_ns"] = g.t_ns;
          x["duration_s"] = g.duration_s;
          x["missing_samples"] = g.missing_samples;
          gaps.append(x);
        }
        d["gaps"] = gaps;
        d["num_gaps"] = r.num_gaps;
        d["gap_seconds"] = r.gap_seconds;
        d["mean"] = r.mean;
        py::list max_run, min_run;
        for (size_t c = 0; c < r.max_run.size(); ++c) {
          max_run.append(RunDict(r.max_run[c]));
          min_run.append(RunDict(r.min_run[c]));
        }
        d["max_run"] = max_run;
        d["min_run"] = min_run;
        d["allan"] = AllanDict(r.allan);
        d["block_s"] = r.block_s;
        d["block_means"] = r.block_means;
        d["block_first_line"] = ToArray(r.block_first_line);
        return d;
      },
      py::arg("path"), py::arg("options") = imu::ImuLogOptions(),
      "Stream an IMU data.csv into its Allan deviation and the static checks' raw material (allan.h).\n"
      "Raises InputError (file:line) on a malformed file; releases the GIL; Ctrl-C interrupts.");

  py::class_<synthetic::ImuStaticOptions>(m, "ImuStaticOptions",
                                          "Options of imu_static_generate (calib/synthetic/imu_static.h).")
      .def(py::init<>())
      .def_readwrite("output", &synthetic::ImuStaticOptions::output)
      .def_readwrite("seed", &synthetic::ImuStaticOptions::seed)
      .def_readwrite("duration_s", &synthetic::ImuStaticOptions::duration_s)
      .def_readwrite("rate_hz", &synthetic::ImuStaticOptions::rate_hz)
      .def_readwrite("bias_instability", &synthetic::ImuStaticOptions::bias_instability)
      .def("check", &synthetic::ImuStaticOptions::Check);

  m.def(
      "imu_static_generate",
      [](const synthetic::ImuStaticOptions& o, py::object progress) {
        PythonHooks hooks(std::move(progress));
        return hooks.Run([&] { return synthetic::GenerateImuStatic(o, hooks.Counter<std::int64_t>()); });
      },
      py::arg("options"), py::arg("progress") = py::none(),
      "Write the imu_static scenario (imu_static.h); returns the SynthSummary. Ctrl-C interrupts.");
}

}  // namespace eurocalib::python
