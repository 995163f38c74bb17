# The private extension eurocalib._core, built into the source package so that the editable
# install in .venv picks it up without a second install step.
file(GLOB BINDING_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cc)
pybind11_add_module(_core NO_EXTRAS ${BINDING_SRCS})  # no LTO: links in seconds
target_link_libraries(_core PRIVATE
  eurocalib_core eurocalib_io eurocalib_camera eurocalib_targets eurocalib_imu eurocalib_spline
  eurocalib_synthetic eurocalib_solvers eurocalib_eval ${OpenCV_LIBS})
set_target_properties(_core PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/eurocalib)
