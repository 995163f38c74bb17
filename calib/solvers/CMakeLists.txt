# Calibration solvers (camera intrinsics/stereo, camera-IMU, ground-truth alignment). Files are
# prefixed by solver: camera_calibration_*, camera_imu_*, groundtruth_*.
eurocalib_add_glob_library(solvers
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera eurocalib_imu eurocalib_spline Ceres::ceres
  PRIVATE_LINK_LIBS ${OpenCV_LIBS}
  # The tests' IMU samples come from the one simulator (calib/synthetic/imu_simulator.h).
  TEST_LINK_LIBS eurocalib_synthetic)
# The two camera-IMU test binaries take about 40 s each, the rest of ctest seconds: a high COST
# makes `ctest -j` start them first (also on a clean build, which has no timings yet), so that
# neither ends the run alone.
set_tests_properties(solvers/camera_imu solvers/camera_imu_model PROPERTIES COST 1000)
