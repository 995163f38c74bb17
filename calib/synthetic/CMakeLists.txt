# OpenCV is public: renderer.h hands out cv::Mat images.
eurocalib_add_glob_library(synthetic
  PUBLIC_LINK_LIBS eurocalib_core eurocalib_io eurocalib_camera eurocalib_imu ${OpenCV_LIBS}
  PRIVATE_LINK_LIBS apriltag::apriltag)
