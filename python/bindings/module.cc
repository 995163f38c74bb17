#include <Python.h>

#include "calib/solvers/common.h"
#include "python/bindings/bindings.h"

PYBIND11_MODULE(_core, m) {
  m.doc() = "eurocalib C++ core (private; use the eurocalib package)";
  // The one interrupt exception of the solvers becomes KeyboardInterrupt here, for every binding.
  // A hook that stopped the run may already have set the Python error (PyErr_CheckSignals
  // raising KeyboardInterrupt, or a progress callback's own exception): that one propagates.
  pybind11::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const eurocalib::solvers::Interrupted&) {
      if (!PyErr_Occurred()) PyErr_SetNone(PyExc_KeyboardInterrupt);
    }
  });
  eurocalib::python::BindIo(m);
  eurocalib::python::BindTargets(m);
  eurocalib::python::BindCamera(m);
  eurocalib::python::BindSynthetic(m);
  eurocalib::python::BindCameraImu(m);
  eurocalib::python::BindGroundTruth(m);
  eurocalib::python::BindEval(m);
  eurocalib::python::BindImuNoise(m);
}
