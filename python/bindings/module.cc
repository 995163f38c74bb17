#include "python/bindings/bindings.h"

PYBIND11_MODULE(_core, m) {
  m.doc() = "eurocalib C++ core (private; use the eurocalib package)";
  eurocalib::python::BindIo(m);
  eurocalib::python::BindTargets(m);
  eurocalib::python::BindCamera(m);
  eurocalib::python::BindSynthetic(m);
  eurocalib::python::BindCameraImu(m);
  eurocalib::python::BindGroundTruth(m);
  eurocalib::python::BindEval(m);
  eurocalib::python::BindImuNoise(m);
}
