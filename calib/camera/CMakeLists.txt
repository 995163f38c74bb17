# Camera models (camera_model.h) and the Ceres reprojection functors (reprojection_cost.h, mostly
# headers, hence Ceres is a public dependency).
eurocalib_add_library(camera SRCS camera_model.cc reprojection_cost.cc PUBLIC_LINK_LIBS eurocalib_core Ceres::ceres)
eurocalib_add_test(camera camera_model SRCS camera_model_test.cc LINK_LIBS eurocalib_camera)
