target_sources(pliant_core PRIVATE
  robot_model.hpp robot_model.cpp
  urdf_loader.hpp urdf_loader.cpp
  kinematics.hpp kinematics.cpp
  collision_model.hpp collision_model.cpp)
