target_sources(pliant_core PRIVATE
  grip_coupling.hpp grip_coupling.cpp
  scene_parameters.hpp scene_parameters.cpp
  shape_scene.hpp shape_scene.cpp
  barrier.hpp
  objective.hpp objective.cpp
  node_targets.hpp node_targets.cpp
  centerline_target.hpp centerline_target.cpp
  joint_limit_barrier.hpp joint_limit_barrier.cpp
  collision_barrier.hpp collision_barrier.cpp
  clearance_barrier.hpp clearance_barrier.cpp
  smoothness.hpp smoothness.cpp
  stability_barrier.hpp stability_barrier.cpp
  user_term.hpp
  reduced_problem.hpp reduced_problem.cpp
  optimizer.hpp optimizer.cpp
  ipopt_optimizer.hpp ipopt_optimizer.cpp
  joint_path.hpp joint_path.cpp
  path_runner.hpp path_runner.cpp
  interactive_controller.hpp interactive_controller.cpp)
