# IMU utilities: noise discretisation and Ceres residuals between states at IMU samples.
eurocalib_add_glob_library(imu PUBLIC_LINK_LIBS eurocalib_core eurocalib_io Ceres::ceres)
