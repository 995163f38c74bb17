cmake_minimum_required(VERSION 3.22)
project(eurocalib LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

# Debian's interpreter owns numpy, OpenCV and mrcal; the bindings must match it.
set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python the bindings are built for")
find_package(Python3 REQUIRED COMPONENTS Interpreter Development)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(apriltag REQUIRED PATHS /usr/share/apriltag/cmake /usr/lib/x86_64-linux-gnu/cmake/apriltag)
find_package(yaml-cpp REQUIRED)
find_package(GTest REQUIRED)

include(cmake/eurocalib_helpers.cmake)
enable_testing()

add_subdirectory(calib)
add_subdirectory(python)
add_subdirectory(bench)
