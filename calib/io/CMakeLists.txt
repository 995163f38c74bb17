eurocalib_add_library(io
  SRCS errors.cc yaml_util.cc sensor_yaml.cc csv.cc ply.cc dataset.cc target_yaml.cc
  PUBLIC_LINK_LIBS eurocalib_core
  PRIVATE_LINK_LIBS yaml-cpp)
eurocalib_add_test(io sensor_yaml SRCS sensor_yaml_test.cc LINK_LIBS eurocalib_io)
eurocalib_add_test(io csv SRCS csv_test.cc LINK_LIBS eurocalib_io)
eurocalib_add_test(io ply SRCS ply_test.cc LINK_LIBS eurocalib_io)
eurocalib_add_test(io fuzz SRCS fuzz_test.cc LINK_LIBS eurocalib_io)
