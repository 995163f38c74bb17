# The private extension eurocalib._core, built into the source package so that the editable
# install in .venv picks it up without a second install step.
file(GLOB BINDING_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cc)
pybind11_add_module(_core NO_EXTRAS ${BINDING_SRCS})  # no LTO: links in seconds
target_link_libraries(_core PRIVATE
  eurocalib_core eurocalib_io eurocalib_camera eurocalib_targets eurocalib_imu eurocalib_spline
  eurocalib_synthetic eurocalib_solvers eurocalib_eval ${OpenCV_LIBS})
set_target_properties(_core PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/eurocalib)
# pybind11 with its numpy, Eigen and STL casters takes about 8 s of a compiler's time to parse,
# in each of the binding files: parsed once instead.
target_precompile_headers(_core PRIVATE
  <pybind11/pybind11.h> <pybind11/eigen.h> <pybind11/numpy.h> <pybind11/stl.h> <pybind11/functional.h>)
