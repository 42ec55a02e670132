#pragma once
// The control tests' small scene: two arms on a base holding a bar between their hands, so a
// scene solves in milliseconds and every control algorithm runs on it in the sanitizer build.

#include <pliant/control/shape_scene.hpp>
#include <pliant/kinematics/collision_model.hpp>
#include <pliant/kinematics/urdf_loader.hpp>
#include <pliant/mesh/generators.hpp>

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

namespace pliant::testing {

// Each arm: a shoulder pitching about y (lifts its hand, 0.3 m out in x) and a wrist rolling
// about x (tilts the bar's end, bending the bar into an arch).
inline std::string two_arms(double lift_limit, bool wrists) {
  auto arm = [&](const char* side, double y) {
    const std::string s(side);
    return "<link name='l1_" + s + "'/><link name='hand_" + s + "'/>"
           "<joint name='j1_" + s + "' type='revolute'><parent link='base'/><child link='l1_" + s + "'/>"
           "<origin xyz='0 " + std::to_string(y) + " 0.3'/><axis xyz='0 -1 0'/>"
           "<limit lower='" + std::to_string(-lift_limit) + "' upper='" + std::to_string(lift_limit) +
           "' velocity='3' effort='1'/></joint>"
           "<joint name='j2_" + s + "' type='" + (wrists ? "revolute" : "fixed") + "'><parent link='l1_" + s +
           "'/><child link='hand_" + s + "'/>"
           "<origin xyz='0.3 0 0'/><axis xyz='1 0 0'/><limit lower='-3' upper='3' velocity='3' effort='1'/></joint>";
  };
  return "<robot name='two_arms'><link name='base'/>" + arm("l", 0.15) + arm("r", -0.15) + "</robot>";
}

/// The two arms holding a 30 x 300 x 30 mm bar over its last 2 cm at each end, solved at theta = 0.
inline std::shared_ptr<ShapeScene> bar_scene(double lift_limit = 1.0, bool wrists = true,
                                             const StaticsOptions& statics = {}) {
  auto robot = std::make_shared<const RobotModel>(load_urdf_string(two_arms(lift_limit, wrists)));
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.03, 0.3, 0.03), {2, 15, 2}, Vec3(0.3, 0.0, 0.3)));
  auto scene =
      std::make_shared<ShapeScene>(robot, mesh, Material{}, Vec3(0, 0, -9.81), 3e4, VecX::Zero(robot->nq()), statics);
  std::vector<Index> left, right;
  for (Index i = 0; i < mesh->num_nodes(); ++i) {
    const double y = mesh->rest_positions()(i, 1);
    if (y > 0.13) left.push_back(i);
    if (y < -0.13) right.push_back(i);
  }
  scene->add_grip("left", robot->link_index("hand_l"), Eigen::Map<VecXi>(left.data(), static_cast<Index>(left.size())));
  scene->add_grip("right", robot->link_index("hand_r"), Eigen::Map<VecXi>(right.data(), static_cast<Index>(right.size())));
  EXPECT_TRUE(scene->solve_reference().converged());
  return scene;
}

/// The node nearest to p (m).
inline Index nearest_node(const ShapeScene& scene, const Vec3& p) {
  const MatX3& X = scene.mesh().rest_positions();
  Index best = 0;
  for (Index i = 1; i < X.rows(); ++i)
    if ((X.row(i).transpose() - p).norm() < (X.row(best).transpose() - p).norm()) best = i;
  return best;
}

/// The node on top of the bar's middle.
inline Index middle_node(const ShapeScene& scene) { return nearest_node(scene, Vec3(0.3, 0.0, 0.31)); }

/// One sphere (3 cm radius) on each hand, 12 cm in toward the other hand and off-centre: the
/// pair is 8 mm apart at theta = 0, and the wrist rolls and shoulder pitches all move it.
inline std::shared_ptr<const CollisionModel> hand_spheres(const RobotModel& robot) {
  return std::make_shared<const CollisionModel>(CollisionModel::from_string(robot,
      "sphere hand_l 0.02 -0.12 0.03 0.03\n"
      "sphere hand_r -0.01 0.12 0.02 0.03\n"));
}

}  // namespace pliant::testing
