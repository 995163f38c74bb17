# Calibration solvers (camera intrinsics/stereo, camera-IMU, ground-truth alignment). Files are
# prefixed by solver: camera_calibration_*, camera_imu_*, groundtruth_*.
eurocalib_add_glob_library(solvers
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera eurocalib_imu eurocalib_spline Ceres::ceres
  PRIVATE_LINK_LIBS ${OpenCV_LIBS})
