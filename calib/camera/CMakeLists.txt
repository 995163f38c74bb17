# Camera models (camera_model.h) and the Ceres reprojection functors (reprojection_cost.h,
# header-only, hence Ceres is a public dependency).
eurocalib_add_library(camera SRCS camera_model.cc PUBLIC_LINK_LIBS eurocalib_core Ceres::ceres)
eurocalib_add_test(camera camera_model SRCS camera_model_test.cc LINK_LIBS eurocalib_camera)
