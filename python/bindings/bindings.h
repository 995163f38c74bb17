// One Bind<Area>(module) per area of the core, aggregated in module.cc.
#pragma once

#include <pybind11/pybind11.h>

namespace eurocalib::python {

void BindIo(pybind11::module_& m);
void BindTargets(pybind11::module_& m);
void BindCamera(pybind11::module_& m);  // camera models + calibrate-cameras
void BindSynthetic(pybind11::module_& m);
void BindCameraImu(pybind11::module_& m);    // calibrate-imu-camera
void BindGroundTruth(pybind11::module_& m);  // align-groundtruth
void BindEval(pybind11::module_& m);         // compare
void BindImuNoise(pybind11::module_& m);     // imu-noise, synth imu_static

}  // namespace eurocalib::python
