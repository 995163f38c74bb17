eurocalib_add_glob_library(targets
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera
  PRIVATE_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag PNG::PNG
  TEST_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag eurocalib_synthetic)
# Its test files define the same helpers (SharedData, ViewOf, Grid) each in its own anonymous
# namespace, which one unity source would see twice: compiled one file at a time.
set_target_properties(test_targets PROPERTIES UNITY_BUILD OFF)
