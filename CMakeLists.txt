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
find_package(PNG REQUIRED)  # PNG frames are decoded with our own handlers (calib/targets/image.cc)
find_package(apriltag REQUIRED PATHS /usr/share/apriltag/cmake /usr/lib/x86_64-linux-gnu/cmake/apriltag)
find_package(yaml-cpp REQUIRED)
find_package(GTest REQUIRED)

# Unity builds (several source files compiled as one, see cmake/eurocalib_helpers.cmake and
# python/CMakeLists.txt) save 70 of the 593 CPU-s of a from-scratch build; `make` turns them on.
# They are off by default for builds through ccache: a unity source #includes its files by
# absolute path, so the objects of one checkout would not be reused by another.
option(EUROCALIB_UNITY_BUILD "compile the gtests and the bindings a few files to a source" OFF)
include(cmake/eurocalib_helpers.cmake)
enable_testing()

add_subdirectory(calib)
if(NOT EUROCALIB_ONLY)
  add_subdirectory(python)
  add_subdirectory(bench)
endif()
