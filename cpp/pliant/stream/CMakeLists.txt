# EGM streaming to the YuMi controller (POSIX sockets and threads only; no libprotobuf: egm.proto
# is the reference the tests check our codec against).
target_sources(pliant_core PRIVATE
  egm_messages.hpp
  egm_codec.hpp egm_codec.cpp
  yumi_joints.hpp yumi_joints.cpp
  trajectory_generator.hpp trajectory_generator.cpp
  realtime_buffers.hpp realtime_buffers.cpp
  udp_socket.hpp udp_socket.cpp
  egm_channel.hpp egm_channel.cpp
  egm_streamer.hpp egm_streamer.cpp
  simulated_controller.hpp simulated_controller.cpp)
