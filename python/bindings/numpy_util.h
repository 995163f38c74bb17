// Helpers every binding file uses: std::vector <-> numpy, and Ctrl-C polling from C++.
#pragma once

#include <algorithm>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

namespace eurocalib::python {

template <typename T>
pybind11::array_t<T> ToArray(const std::vector<T>& v) {
  pybind11::array_t<T> a(static_cast<pybind11::ssize_t>(v.size()));
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}

template <typename T>
std::vector<T> FromArray(const pybind11::array_t<T, pybind11::array::c_style | pybind11::array::forcecast>& a) {
  return std::vector<T>(a.data(), a.data() + a.size());
}

// For solver callbacks running without the GIL: takes the GIL, runs Python's signal handlers and
// says whether one raised (a KeyboardInterrupt is then pending for error_already_set).
inline bool InterruptRequested() {
  pybind11::gil_scoped_acquire gil;
  return PyErr_CheckSignals() != 0;
}

}  // namespace eurocalib::python
