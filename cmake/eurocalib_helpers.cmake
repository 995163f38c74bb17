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

# eurocalib_add_test(MODULE NAME SRCS ... LINK_LIBS ...): gtest binary registered as
# MODULE/NAME, so `ctest -R io/` runs one module. Tests find ../shared through
# EUROCALIB_SHARED_DATA and skip when it is absent.
# Test binaries are not part of `all` (a third of the build's compile time): the libraries and
# the Python extension are what the CLI needs, and `cmake --build --target eurocalib_tests`
# builds the tests.
if(NOT TARGET eurocalib_tests)
  add_custom_target(eurocalib_tests)
endif()
function(eurocalib_add_test MODULE NAME)
  cmake_parse_arguments(ARG "" "" "SRCS;LINK_LIBS" ${ARGN})
  set(target test_${MODULE}_${NAME})
  add_executable(${target} EXCLUDE_FROM_ALL ${ARG_SRCS})
  add_dependencies(eurocalib_tests ${target})
  target_link_libraries(${target} PRIVATE ${ARG_LINK_LIBS} GTest::gtest GTest::gtest_main)
  add_test(NAME ${MODULE}/${NAME} COMMAND ${target})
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
