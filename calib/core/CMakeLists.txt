eurocalib_add_library(core PUBLIC_LINK_LIBS Eigen3::Eigen)
eurocalib_add_test(core rigid3d SRCS rigid3d_test.cc LINK_LIBS eurocalib_core)
