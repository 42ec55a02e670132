#pragma once
/// @file
/// The grip energy E_grip = K/2 sum_e sum_{i in G_e} |x_i - T_e(theta) l_i|^2: springs tying the
/// gripped nodes to points fixed in the grippers, placed by forward kinematics.

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/kinematics/kinematics.hpp>

#include <memory>
#include <string>
#include <vector>

namespace pliant {

/// One gripper holding a set of nodes.
struct Grip {
  std::string name;
  int link = -1;     ///< the gripper frame link
  VecXi nodes;       ///< gripped node indices
  MatX3 local;       ///< l_i: the nodes' rest positions in the gripper frame at theta0 (m)
  /// o: a rigid offset of the whole grip in the gripper frame (m): the springs hold node i at
  /// l_i + o, i.e. the object sits that far off where it was recorded (a calibration parameter).
  Vec3 offset = Vec3::Zero();
  /// l_i + o, the point of the gripper frame that holds the k-th node.
  Vec3 held_point(Index k) const { return local.row(k).transpose() + offset; }
};

/// Couples a robot to the mesh nodes its grippers hold. The springs are one AnchorSprings term
/// of the statics problem whose targets follow T_e(theta) l_i; their Hessian K I does not
/// depend on theta, so a factorization stays valid when only theta changes.
class GripCoupling {
 public:
  /// @param[in] robot the robot model. @param[in] num_nodes #V of the mesh.
  /// @param[in] stiffness K (N/m), > 0.
  GripCoupling(std::shared_ptr<const RobotModel> robot, Index num_nodes, double stiffness);

  /// Record a grip: nodes with their rest positions (k x 3, world, m) held by `link` at the
  /// reference configuration theta0. Must be called before springs() is first used.
  /// @throws std::invalid_argument / std::out_of_range for bad indices, sizes, a node gripped twice.
  void add_grip(const std::string& name, int link, ConstRef<VecXi> nodes, ConstRef<MatX3> rest_positions,
                ConstRef<VecX> theta0);

  /// The spring term to add to the statics problem (created on first call; grips are then frozen).
  std::shared_ptr<AnchorSprings> springs();
  /// Place the springs' targets at T_e(theta) l_i. @throws std::invalid_argument for a bad theta.
  void set_theta(ConstRef<VecX> theta);
  const VecX& theta() const { return theta_; }

  /// dF/dtheta (3n x nq): rows of gripped node i are K J_i(theta), J_i the point Jacobian of l_i.
  /// @pre set_theta.
  MatX force_theta_jacobian() const;
  /// (dF/dtheta)^T lambda for a 3n vector lambda, without forming dF/dtheta: sum_i K J_i^T lambda_i.
  VecX force_theta_jacobian_transpose_times(const VecX& lambda) const;
  /// dF/do (3n x 3 #grips): rows of gripped node i of grip e, columns 3e..3e+2, are K R_e(theta),
  /// the gripper frame's rotation; other entries zero. @pre set_theta.
  MatX force_offset_jacobian() const;
  /// dF/dK (3n): -(x_i - t_i) at gripped nodes, zero elsewhere. @pre springs() exists.
  VecX force_stiffness_derivative(const VecX& x) const;
  /// Set the rigid offset o (m, gripper frame) of grip `grip` (index in grips()); the targets move at once.
  /// @throws std::out_of_range for a bad index, std::invalid_argument for a non-finite offset.
  void set_offset(Index grip, const Vec3& offset);
  /// Change K (N/m), > 0. @throws std::invalid_argument otherwise.
  void set_stiffness(double stiffness);

  /// The current spring targets T_e(theta) l_i of all gripped nodes (k x 3), in springs() order.
  const MatX3& targets() const { return targets_; }
  /// All gripped nodes in springs() order.
  const VecXi& nodes() const { return all_nodes_; }
  const std::vector<Grip>& grips() const { return grips_; }
  /// K (N/m): the springs' own value once they exist (someone may change it there).
  double stiffness() const { return springs_ ? springs_->stiffness() : stiffness_; }
  const RobotModel& robot() const { return *robot_; }
  const RobotData& robot_data() const { return data_; }

 private:
  std::shared_ptr<const RobotModel> robot_;
  Index num_nodes_;
  double stiffness_;
  std::vector<Grip> grips_;
  std::shared_ptr<AnchorSprings> springs_;
  RobotData data_;
  VecX theta_;
  VecXi all_nodes_;
  MatX3 targets_;
  std::vector<char> gripped_;
};

}  // namespace pliant
