eurocalib_add_glob_library(targets
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera
  PRIVATE_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag PNG::PNG
  TEST_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag PNG::PNG eurocalib_synthetic)
# Its test files define the same helpers (SharedData, ViewOf, Grid) each in its own anonymous
# namespace, which one unity source would see twice: compiled one file at a time.
set_target_properties(test_targets PROPERTIES UNITY_BUILD OFF)

# libdeflate (Debian libdeflate-dev), when present, inflates 8-bit grey PNG frames about twice
# as fast as zlib through libpng (calib/targets/image.cc); without it libpng decodes them all.
find_path(LIBDEFLATE_INCLUDE_DIR libdeflate.h)
find_library(LIBDEFLATE_LIBRARY deflate)
if(LIBDEFLATE_INCLUDE_DIR AND LIBDEFLATE_LIBRARY)
  target_include_directories(eurocalib_targets PRIVATE ${LIBDEFLATE_INCLUDE_DIR})
  target_link_libraries(eurocalib_targets PRIVATE ${LIBDEFLATE_LIBRARY})
  target_compile_definitions(eurocalib_targets PRIVATE EUROCALIB_HAVE_LIBDEFLATE)
else()
  message(STATUS "libdeflate not found: PNG frames decoded by libpng alone (slower)")
endif()
