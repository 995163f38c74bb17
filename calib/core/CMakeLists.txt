# Header-only: rigid transforms, SO(3), the solvers' manifolds, statistics, time, constants.
eurocalib_add_library(core PUBLIC_LINK_LIBS Eigen3::Eigen Ceres::ceres)
eurocalib_add_test(core rigid3d SRCS rigid3d_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core so3 SRCS so3_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core statistics SRCS statistics_test.cc LINK_LIBS eurocalib_core)
