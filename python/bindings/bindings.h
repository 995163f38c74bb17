// One Bind<Area>(module) per area of the core, aggregated in module.cc.
#pragma once

#include <pybind11/pybind11.h>

namespace eurocalib::python {

void BindIo(pybind11::module_& m);
void BindTargets(pybind11::module_& m);
void BindCamera(pybind11::module_& m);
void BindSynthetic(pybind11::module_& m);
void BindSolvers(pybind11::module_& m);
void BindEval(pybind11::module_& m);

}  // namespace eurocalib::python
