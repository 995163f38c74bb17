# Rigid transforms, SO(3), the solvers' manifolds, statistics, time, stream gaps, constants, the
# worker pool: headers, and the manifolds' autodiff instantiated once in manifolds.cc; plane-to-image
# homographies (homography.cc).
find_package(Threads REQUIRED)
eurocalib_add_library(core SRCS manifolds.cc homography.cc PUBLIC_LINK_LIBS Eigen3::Eigen Ceres::ceres Threads::Threads)
eurocalib_add_test(core rigid3d SRCS rigid3d_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core gaps SRCS gaps_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core so3 SRCS so3_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core statistics SRCS statistics_test.cc LINK_LIBS eurocalib_core)
eurocalib_add_test(core thread_pool SRCS thread_pool_test.cc LINK_LIBS eurocalib_core)
# Its fit against cv::findHomography's.
eurocalib_add_test(core homography SRCS homography_test.cc LINK_LIBS eurocalib_core ${OpenCV_LIBS})
