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
# With EUROCALIB_UNITY_BUILD, the binding files are compiled three to a unity source: each
# instantiates the same pybind11 casters (numpy, Eigen, STL) and function wrappers, which one
# source compiles and optimises once
# (from scratch without ccache the module took 85 CPU-s file by file, 54 CPU-s so). Grouped by hand:
# files of a group share one anonymous namespace, so their helpers' names must differ (three files
# have a BindOptions); bind_io.cc and bind_targets.cc come last in theirs (alphabetical order)
# because their `using namespace` would reach the files after them. A new binding file is
# compiled on its own until it is given a group.
if(EUROCALIB_UNITY_BUILD)
  set_target_properties(_core PROPERTIES UNITY_BUILD ON UNITY_BUILD_MODE GROUP)
  set_source_files_properties(bindings/bind_camera.cc bindings/bind_eval.cc bindings/bind_io.cc
    PROPERTIES UNITY_GROUP camera_eval_io)
  set_source_files_properties(bindings/bind_camera_imu.cc bindings/bind_imu_noise.cc bindings/bind_targets.cc
    PROPERTIES UNITY_GROUP camera_imu_noise_targets)
  set_source_files_properties(bindings/bind_groundtruth.cc bindings/bind_synthetic.cc bindings/module.cc
    PROPERTIES UNITY_GROUP groundtruth_synthetic_module)
endif()
