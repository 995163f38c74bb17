# eurocalib_add_library(NAME SRCS ... PUBLIC_LINK_LIBS ... PRIVATE_LINK_LIBS ...)
# One static library per calib/ module, target name eurocalib_<NAME>. A module without
# sources becomes an INTERFACE (header-only) target.
function(eurocalib_add_library NAME)
  cmake_parse_arguments(ARG "" "" "SRCS;PUBLIC_LINK_LIBS;PRIVATE_LINK_LIBS" ${ARGN})
  set(target eurocalib_${NAME})
  if(ARG_SRCS)
    add_library(${target} STATIC ${ARG_SRCS})
    target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(${target} PUBLIC ${ARG_PUBLIC_LINK_LIBS} PRIVATE ${ARG_PRIVATE_LINK_LIBS})
    target_compile_options(${target} PRIVATE -Wall -Wextra)
  else()
    add_library(${target} INTERFACE)
    target_include_directories(${target} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${target} INTERFACE ${ARG_PUBLIC_LINK_LIBS})
  endif()
endfunction()

# eurocalib_add_test(MODULE NAME SRCS ... LINK_LIBS ...): the tests of SRCS registered with ctest
# as MODULE/NAME, so `ctest -R io/` runs one module. Tests find ../shared through
# EUROCALIB_SHARED_DATA and skip when it is absent.
# A module's test files all go into one gtest binary, test_MODULE: one link (each links Ceres,
# OpenCV and the module's libraries) per module instead of per file. Every test file is compiled
# with one precompiled gtest/Eigen header, made once for all modules (eurocalib_test_pch): it
# saves about 2 CPU-s of the 4-9 s a test file takes and costs 8 s to make, so one per module
# would cost more than it saves. ctest still runs each file as its own test and process,
# MODULE/NAME, through a --gtest_filter of the TEST(Suite, Name) lines read from its sources, so
# `ctest -j` keeps its parallelism and a file's tests run as they did alone.
# Test binaries are not part of `all` (a third of the build's compile time): the libraries and
# the Python extension are what the CLI needs, and `cmake --build --target eurocalib_tests`
# builds the tests.
# With EUROCALIB_UNITY_BUILD, a module's test files are compiled four to a source (#include of
# each file): the headers they share (Ceres, the solvers', the simulators') are parsed and their
# templates instantiated once per four files. From scratch without ccache the gtests took
# 196 CPU-s one file at a time and 157 CPU-s four at a time (the solvers' sources of four files
# are already the longest of the build; more per source would leave a core idle at its end). A
# module whose test files define the same helper names turns it off (UNITY_BUILD OFF on
# test_<module>).
set(EUROCALIB_TEST_UNITY_BATCH 4 CACHE STRING "test files compiled as one unity source")
if(NOT TARGET eurocalib_tests)
  add_custom_target(eurocalib_tests)
  set(pch_src ${PROJECT_BINARY_DIR}/eurocalib_test_pch.cc)
  if(NOT EXISTS ${pch_src})
    file(WRITE ${pch_src} "// Owner of the tests' precompiled header (cmake/eurocalib_helpers.cmake).\n")
  endif()
  add_library(eurocalib_test_pch OBJECT EXCLUDE_FROM_ALL ${pch_src})
  target_link_libraries(eurocalib_test_pch PRIVATE GTest::gtest Eigen3::Eigen Ceres::ceres)
  target_precompile_headers(eurocalib_test_pch PRIVATE <gtest/gtest.h> <Eigen/Core> <Eigen/Geometry>)
  # Compiled as the test executables are (-fPIE, not a library's -fPIC), or GCC would not use it.
  set_target_properties(eurocalib_test_pch PROPERTIES POSITION_INDEPENDENT_CODE OFF)
  target_compile_options(eurocalib_test_pch PRIVATE -fPIE)
endif()
function(eurocalib_add_test MODULE NAME)
  cmake_parse_arguments(ARG "" "" "SRCS;LINK_LIBS" ${ARGN})
  set(target test_${MODULE})
  if(NOT TARGET ${target})
    add_executable(${target} EXCLUDE_FROM_ALL)
    add_dependencies(eurocalib_tests ${target})
    if(EUROCALIB_UNITY_BUILD)
      set_target_properties(${target} PROPERTIES
        UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${EUROCALIB_TEST_UNITY_BATCH})
    endif()
    target_link_libraries(${target} PRIVATE GTest::gtest GTest::gtest_main)
    target_precompile_headers(${target} REUSE_FROM eurocalib_test_pch)
  endif()
  target_sources(${target} PRIVATE ${ARG_SRCS})
  target_link_libraries(${target} PRIVATE ${ARG_LINK_LIBS})
  set(filter "")
  foreach(src ${ARG_SRCS})
    if(NOT IS_ABSOLUTE ${src})
      set(src ${CMAKE_CURRENT_SOURCE_DIR}/${src})
    endif()
    # A TEST added to the file must reach its filter: its edit re-runs the configuration.
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${src})
    file(STRINGS ${src} lines REGEX "^TEST(_F)?\\([A-Za-z0-9_]+, *[A-Za-z0-9_]+\\)")
    foreach(line ${lines})
      string(REGEX REPLACE "^TEST(_F)?\\(([A-Za-z0-9_]+), *([A-Za-z0-9_]+)\\).*" "\\2.\\3" name "${line}")
      list(APPEND filter ${name})
    endforeach()
  endforeach()
  if(NOT filter)
    message(FATAL_ERROR "${MODULE}/${NAME}: no TEST(Suite, Name) or TEST_F line found in ${ARG_SRCS}")
  endif()
  list(JOIN filter ":" filter)
  add_test(NAME ${MODULE}/${NAME} COMMAND ${target} --gtest_filter=${filter})
  set_tests_properties(${MODULE}/${NAME} PROPERTIES
    ENVIRONMENT "EUROCALIB_SHARED_DATA=${PROJECT_SOURCE_DIR}/../shared/data")
endfunction()

# eurocalib_add_glob_library(NAME PUBLIC_LINK_LIBS ... PRIVATE_LINK_LIBS ...): a module whose
# library is every *.cc in the folder except *_test.cc, and whose tests are every *_test.cc
# (ctest name NAME/<file stem without _test>). For modules several people add files to.
function(eurocalib_add_glob_library NAME)
  cmake_parse_arguments(ARG "" "" "PUBLIC_LINK_LIBS;PRIVATE_LINK_LIBS;TEST_LINK_LIBS" ${ARGN})
  file(GLOB all_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
  file(GLOB test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
  set(lib_srcs ${all_srcs})
  if(test_srcs)
    list(REMOVE_ITEM lib_srcs ${test_srcs})
  endif()
  if(NOT lib_srcs)
    eurocalib_add_library(${NAME} PUBLIC_LINK_LIBS ${ARG_PUBLIC_LINK_LIBS})
    return()
  endif()
  eurocalib_add_library(${NAME} SRCS ${lib_srcs}
    PUBLIC_LINK_LIBS ${ARG_PUBLIC_LINK_LIBS} PRIVATE_LINK_LIBS ${ARG_PRIVATE_LINK_LIBS})
  foreach(t ${test_srcs})
    get_filename_component(stem ${t} NAME_WE)
    string(REGEX REPLACE "_test$" "" stem ${stem})
    eurocalib_add_test(${NAME} ${stem} SRCS ${t} LINK_LIBS eurocalib_${NAME} ${ARG_TEST_LINK_LIBS})
  endforeach()
endfunction()
