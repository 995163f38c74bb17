eurocalib_add_glob_library(eval PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera
  PRIVATE_LINK_LIBS Ceres::ceres)
