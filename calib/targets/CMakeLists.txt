eurocalib_add_glob_library(targets
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera
  PRIVATE_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag PNG::PNG
  TEST_LINK_LIBS ${OpenCV_LIBS} apriltag::apriltag eurocalib_synthetic)
