# The streaming tests of pliant_tests (included from tests/cpp/CMakeLists.txt).
# libprotobuf is a test-only dependency: protoc compiles our egm.proto so the tests can prove the
# hand-written codec byte-identical to protobuf in both directions.
find_package(Protobuf REQUIRED)
set(_egm_proto ${PROJECT_SOURCE_DIR}/cpp/pliant/stream/egm.proto)
set(_egm_pb_dir ${CMAKE_CURRENT_BINARY_DIR}/egm_pb)
file(MAKE_DIRECTORY ${_egm_pb_dir})
add_custom_command(
  OUTPUT ${_egm_pb_dir}/egm.pb.cc ${_egm_pb_dir}/egm.pb.h
  COMMAND protobuf::protoc --cpp_out=${_egm_pb_dir} -I ${PROJECT_SOURCE_DIR}/cpp/pliant/stream ${_egm_proto}
  DEPENDS ${_egm_proto} protobuf::protoc
  COMMENT "protoc egm.proto (test reference for the EGM codec)")
# generated code gets no warning flags of ours
add_library(pliant_egm_pb OBJECT ${_egm_pb_dir}/egm.pb.cc)
target_include_directories(pliant_egm_pb PUBLIC ${_egm_pb_dir})
target_link_libraries(pliant_egm_pb PUBLIC protobuf::libprotobuf)

target_sources(pliant_tests PRIVATE
  stream/alloc_counter.hpp stream/alloc_counter.cpp
  stream/stream_test_utils.hpp
  stream/test_egm_codec.cpp
  stream/test_yumi_joints.cpp
  stream/test_trajectory_generator.cpp
  stream/test_egm_channel.cpp
  stream/test_no_allocation.cpp
  stream/test_loopback.cpp)
target_link_libraries(pliant_tests PRIVATE pliant_egm_pb)
# count C allocations made by our own (statically linked) code, on top of operator new
target_link_options(pliant_tests PRIVATE -Wl,--wrap=malloc -Wl,--wrap=calloc -Wl,--wrap=realloc)
