// eurocalib._core: the synthetic-data generator (calib/synthetic/generator.h).
#include <pybind11/eigen.h>
#include <pybind11/functional.h>
#include <pybind11/stl.h>

#include "calib/synthetic/generator.h"
#include "calib/synthetic/imu_simulator.h"
#include "calib/synthetic/target_texture.h"
#include "python/bindings/bindings.h"
#include "python/bindings/numpy_util.h"

namespace py = pybind11;

namespace eurocalib::python {

void BindSynthetic(py::module_& m) {
  using synthetic::RenderOptions;
  using synthetic::SynthOptions;
  using synthetic::SynthSummary;

  py::class_<RenderOptions>(m, "SynthRenderOptions", "Image formation of the generator (renderer.h).")
      .def(py::init<>())
      .def_readwrite("supersampling", &RenderOptions::supersampling, "ss x ss samples per pixel")
      .def_readwrite("blur_sigma_px", &RenderOptions::blur_sigma_px, "Gaussian PSF sigma [px]")
      .def_readwrite("vignetting", &RenderOptions::vignetting, "brightness loss at the corner")
      .def_readwrite("noise", &RenderOptions::noise)
      .def_readwrite("read_noise_dn", &RenderOptions::read_noise_dn)
      .def_readwrite("shot_noise_gain", &RenderOptions::shot_noise_gain);

  py::class_<SynthOptions>(m, "SynthOptions", "Options of eurocalib synth (generator.h).")
      .def(py::init<>())
      .def_readwrite("output", &SynthOptions::output)
      .def_readwrite("scenario", &SynthOptions::scenario)
      .def_readwrite("seed", &SynthOptions::seed)
      .def_readwrite("duration_s", &SynthOptions::duration_s)
      .def_readwrite("num_cameras", &SynthOptions::num_cameras)
      .def_readwrite("time_offset_s", &SynthOptions::time_offset_s)
      .def_readwrite("write_images", &SynthOptions::write_images)
      .def_readwrite("ideal", &SynthOptions::ideal)
      .def_readwrite("motion_blur", &SynthOptions::motion_blur)
      .def_readwrite("num_threads", &SynthOptions::num_threads)
      .def_readwrite("camera_rate_hz", &SynthOptions::camera_rate_hz)
      .def_readwrite("imu_rate_hz", &SynthOptions::imu_rate_hz)
      .def_readwrite("gravity_magnitude", &SynthOptions::gravity_magnitude, "m/s^2")
      .def_readwrite("imu_correlated_error_sigma", &SynthOptions::imu_correlated_error_sigma,
                     "Gauss-Markov IMU error not in sensor.yaml, in units of the white-noise sigma (0: off)")
      .def_readwrite("imu_correlated_error_time_s", &SynthOptions::imu_correlated_error_time_s)
      .def_readwrite("render", &SynthOptions::render);

  py::class_<SynthSummary>(m, "SynthSummary")
      .def_readonly("scenario", &SynthSummary::scenario)
      .def_readonly("duration_s", &SynthSummary::duration_s)
      .def_readonly("num_cameras", &SynthSummary::num_cameras)
      .def_readonly("frames_per_camera", &SynthSummary::frames_per_camera)
      .def_readonly("imu_samples", &SynthSummary::imu_samples)
      .def_readonly("tracker_samples", &SynthSummary::tracker_samples)
      .def_readonly("mean_corners_per_frame", &SynthSummary::mean_corners_per_frame)
      .def_readonly("frames_with_target", &SynthSummary::frames_with_target)
      .def_readonly("seconds", &SynthSummary::seconds);

  m.def("synth_scenarios", &synthetic::ScenarioNames, "Names of the generator's scenarios.");

  m.def(
      "synth_measure_imu",
      [](const Eigen::MatrixXd& true_rates, std::int64_t period_ns, const synthetic::Vector6d& noise_density,
         const synthetic::Vector6d& random_walk, const synthetic::Vector6d& instability_sigma,
         const synthetic::Vector6d& correlation_time_s, const synthetic::Vector6d& initial_bias,
         std::uint64_t seed) {
        synthetic::ImuSensorModel sensor;
        sensor.noise_density = noise_density;
        sensor.random_walk = random_walk;
        sensor.instability.sigma = instability_sigma;
        sensor.instability.correlation_time_s = correlation_time_s;
        sensor.gyro_bias0 = initial_bias.head<3>();
        sensor.accel_bias0 = initial_bias.tail<3>();
        py::gil_scoped_release release;
        return synthetic::MeasureImu(true_rates, 0, period_ns, sensor, seed).measurements;
      },
      py::arg("true_rates"), py::arg("period_ns"), py::arg("noise_density"), py::arg("random_walk"),
      py::arg("instability_sigma"), py::arg("correlation_time_s"), py::arg("initial_bias"), py::arg("seed"),
      "The library's IMU sensor model (imu_simulator.h) applied to n x 6 true rates (gyro rad/s, accel "
      "m/s^2) sampled every period_ns: per-axis white noise, bias random walk, Gauss-Markov instability, "
      "initial bias. Returns the n x 6 measurements.");

  m.def(
      "synth_generate",
      [](const SynthOptions& options, py::object progress) {
        PythonHooks hooks(std::move(progress));
        return hooks.Run([&] { return synthetic::Generate(options, hooks.Counter<int>()); });
      },
      py::arg("options"), py::arg("progress") = py::none(),
      "Write a synthetic dataset (see data_specs/synth.md). progress(done, total) is optional.");

  m.def(
      "synth_tag36h11_cells",
      [](int id) {
        const auto cells = synthetic::Tag36h11Cells(id);
        return std::vector<bool>(cells.begin(), cells.end());
      },
      py::arg("id"), "10x10 cells (row-major from the top-left, True = white) of a 2-bit-border tag.");
}

}  // namespace eurocalib::python
