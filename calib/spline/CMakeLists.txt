# Header-only B-spline templates (bspline.h; SO(3) maths from calib/core/so3.h); tests beside them.
eurocalib_add_library(spline PUBLIC_LINK_LIBS eurocalib_core Eigen3::Eigen)
eurocalib_add_test(spline bspline SRCS bspline_test.cc LINK_LIBS eurocalib_spline Ceres::ceres)
