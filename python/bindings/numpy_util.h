// Helpers every binding file uses: std::vector <-> numpy, camera parameters, result structs as
// dicts, Ctrl-C polling from C++, and the run hooks (interrupt + progress) a solver gets when
// Python calls it.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "calib/camera/camera_model.h"
#include "calib/imu/imu_intrinsics.h"
#include "calib/solvers/common.h"

namespace eurocalib::python {

// Arrays taken from Python: C-contiguous, converted from any numeric dtype.
template <typename T>
using InArray = pybind11::array_t<T, pybind11::array::c_style | pybind11::array::forcecast>;
using I64Array = InArray<std::int64_t>;
using IntArray = InArray<int>;

template <typename T>
pybind11::array_t<T> ToArray(const std::vector<T>& v) {
  pybind11::array_t<T> a(static_cast<pybind11::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

template <typename T>
std::vector<T> FromArray(const InArray<T>& a) {
  return std::vector<T>(a.data(), a.data() + a.size());
}

// imu::ImuModel <-> its name in Python and on the command line; an unknown name is a ValueError.
inline const char* ImuModelName(imu::ImuModel m) {
  switch (m) {
    case imu::ImuModel::kCalibrated:
      return "calibrated";
    case imu::ImuModel::kScaleMisalignment:
      return "scale-misalignment";
    case imu::ImuModel::kAuto:
      return "auto";
  }
  return "";
}

inline imu::ImuModel ParseImuModel(const std::string& name) {
  for (const imu::ImuModel m :
       {imu::ImuModel::kCalibrated, imu::ImuModel::kScaleMisalignment, imu::ImuModel::kAuto}) {
    if (name == ImuModelName(m)) return m;
  }
  throw std::invalid_argument("imu_model " + name + " (expected calibrated, scale-misalignment or auto)");
}

// Camera parameters [fu fv cu cv d0 d1 d2 d3] from a Python sequence; throws
// std::invalid_argument (ValueError) for another length.
inline std::array<double, kNumCameraParams> ParamsFromList(const std::vector<double>& p) {
  if (p.size() != kNumCameraParams) {
    throw std::invalid_argument("camera params: " + std::to_string(p.size()) +
                                " values (expected 8: fu fv cu cv d0 d1 d2 d3)");
  }
  std::array<double, kNumCameraParams> out;
  std::copy(p.begin(), p.end(), out.begin());
  return out;
}

// Every property of a bound object as a plain dict keyed by the property's name. A result struct
// is bound once as a class, each field with its Python name; the solvers hand Python a dict of it
// (Eigen members become numpy arrays that keep the object alive).
inline pybind11::dict PropertiesDict(const pybind11::object& obj) {
  const pybind11::handle property(reinterpret_cast<PyObject*>(&PyProperty_Type));
  pybind11::dict d;
  for (const auto& item : pybind11::dict(pybind11::type::of(obj).attr("__dict__"))) {
    if (pybind11::isinstance(item.second, property)) d[item.first] = obj.attr(item.first);
  }
  return d;
}

// For solver callbacks running without the GIL: takes the GIL, runs Python's signal handlers and
// says whether one raised (a KeyboardInterrupt is then pending for error_already_set).
inline bool InterruptRequested() {
  pybind11::gil_scoped_acquire gil;
  return PyErr_CheckSignals() != 0;
}

// The one bridge between a long C++ call and Python: the GIL released around it, Ctrl-C (and any
// signal whose handler raises) polled, a progress callable called back with the GIL.
//
//   PythonHooks hooks(progress);                 // progress: a callable or None
//   return hooks.Run([&] { return Solve(..., hooks.hooks()); });                     // a solver
//   return hooks.Run([&] { return Stream(..., hooks.Counter<std::int64_t>()); });    // a counter
//   return hooks.Run([&] { return Read(..., hooks.Poll()); });                       // a poll
//
// hooks() is a solver's RunHooks: `interrupted` runs Python's signal handlers, `progress` calls the
// callable with a dict {stage, stage_index, num_stages, iteration, max_iterations, cost}
// (solvers::Progress). Counter() is the (done, total) -> keep-going callback of the streaming cores
// (detection, rendering, the static IMU), calling the callable with (done, total); Poll() a
// () -> stop callback. An exception the callable raises, or a signal's, stops the run: it is kept
// as the pending Python error, every later poll says stop, and Run() raises it once the core has
// returned or thrown (a core stopped by a poll may throw its own "interrupted" or return a partial
// result: either way Python sees the pending error, KeyboardInterrupt for Ctrl-C). Construct, call
// Run() and destroy with the GIL held.
class PythonHooks {
 public:
  explicit PythonHooks(pybind11::object progress = pybind11::none()) : progress_(std::move(progress)) {
    hooks_.interrupted = [this] { return Stop(); };
    if (!progress_.is_none()) hooks_.progress = [this](const solvers::Progress& p) { Report(p); };
  }
  PythonHooks(const PythonHooks&) = delete;
  PythonHooks& operator=(const PythonHooks&) = delete;

  const solvers::RunHooks& hooks() const { return hooks_; }

  std::function<bool()> Poll() {
    return [this] { return Stop(); };
  }

  template <typename Int>
  std::function<bool(Int, Int)> Counter() {
    return [this](Int done, Int total) {
      if (Stop()) return false;
      if (progress_.is_none()) return true;
      pybind11::gil_scoped_acquire gil;
      try {
        progress_(done, total);
      } catch (pybind11::error_already_set& e) {
        e.restore();
        stopped_ = true;
        return false;
      }
      return true;
    };
  }

  // f() with the GIL released; its result, or the pending Python error once f has stopped.
  template <typename F>
  auto Run(F&& f) -> decltype(f()) {
    std::optional<decltype(f())> r;
    {
      pybind11::gil_scoped_release release;
      try {
        r.emplace(f());
      } catch (const std::exception&) {
        if (!stopped_) throw;  // the core's own error; a stopped core's "interrupted" is dropped
      }
    }
    RaisePending();
    if (!r) {  // stopped by a poll, no Python error left (a handler that raised nothing)
      PyErr_SetNone(PyExc_KeyboardInterrupt);
      throw pybind11::error_already_set();
    }
    return std::move(*r);
  }

  // For a caller that releases the GIL itself: the error a hook kept, raised (with the GIL).
  void RaisePending() const {
    if (PyErr_Occurred()) throw pybind11::error_already_set();
  }

 private:
  // Whether the run should stop: a pending Python error or a signal handler that raised.
  bool Stop() {
    if (stopped_) return true;
    pybind11::gil_scoped_acquire gil;
    stopped_ = PyErr_Occurred() != nullptr || PyErr_CheckSignals() != 0;
    return stopped_;
  }

  void Report(const solvers::Progress& p) {
    pybind11::gil_scoped_acquire gil;
    if (PyErr_Occurred()) return;  // stopping already: never call Python with an error pending
    try {
      pybind11::dict d;
      d["stage"] = p.stage;
      d["stage_index"] = p.stage_index;
      d["num_stages"] = p.num_stages;
      d["iteration"] = p.iteration;
      d["max_iterations"] = p.max_iterations;
      d["cost"] = p.cost;
      progress_(d);
    } catch (pybind11::error_already_set& e) {
      e.restore();
    }
  }

  pybind11::object progress_;
  solvers::RunHooks hooks_;
  std::atomic<bool> stopped_{false};
};

}  // namespace eurocalib::python
