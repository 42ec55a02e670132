#pragma once
/// @file
/// Object-robot clearance: soft barriers keeping the object's surface nodes out of the robot's
/// collision spheres, O = sum_i sum_s b(g_is), g_is = |x_i - c_s(theta)| - r_s, with the same C^2
/// one-sided barrier as the joint limits and self-collision. The grips are left out: the
/// gripped nodes, and the spheres of the rigid bodies that hold a grip (the gripper, its fingers
/// and the flange), which hold the object by design.

#include <pliant/control/barrier.hpp>
#include <pliant/control/objective.hpp>
#include <pliant/kinematics/collision_model.hpp>

#include <memory>

namespace pliant {

/// The clearance of the object from the robot at one state.
struct Clearance {
  double distance = 1e300;  ///< smallest signed node-sphere distance (m; < 0 inside a sphere)
  int node = -1;            ///< the node
  int link = -1;            ///< the link carrying the sphere
};

class ClearanceBarrier final : public ObjectiveTerm {
 public:
  /// @param[in] nodes the object's nodes to keep out (its surface nodes without the gripped ones).
  /// @param[in] num_nodes #V of the mesh (x has 3 #V entries).
  /// @param[in] grip_links links that hold the object: the spheres of their rigid bodies are
  /// not checked. Holds its own FK workspace: one term per thread.
  /// @throws std::invalid_argument for a null model, a node outside [0, num_nodes), a bad link
  /// index or barrier.
  ClearanceBarrier(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const CollisionModel> collision,
                   ConstRef<VecXi> nodes, Index num_nodes, const std::vector<int>& grip_links,
                   const Barrier& barrier = default_barrier());
  /// Active below 5 mm of clearance, quadratic (stiffness 1e4 per m^2) from 7.5 mm.
  static Barrier default_barrier() { return Barrier{1e4, 0.005, 0.0025}; }

  std::string name() const override { return "clearance_barrier"; }
  bool depends_on_x() const override { return true; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;

  /// Least-squares form, one residual per node: r_i = sqrt(2 w sum_s b(g_is)), so that Gauss-
  /// Newton sees the barrier's curvature along the violated directions. dr_i = (w sum_s b' dg_is)
  /// / r_i, which tends to 0 with r_i (b' = O(v^2), r = O(v^1.5)).
  Index num_residuals() const override { return nodes_.size(); }
  void residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const override;
  void residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const override;

  /// The closest node-sphere pair over the checked nodes and spheres (not limited to the
  /// barrier's activation distance).
  Clearance clearance(const VecX& x, const VecX& theta) const;
  const VecXi& nodes() const { return nodes_; }
  const Barrier& barrier() const { return barrier_; }

 private:
  // the node-sphere contacts closer than margin, per node, at (x, theta); valid until the next call
  const std::vector<std::vector<PointContact>>& contacts(const VecX& x, const VecX& theta, double margin) const;
  std::shared_ptr<const RobotModel> robot_;
  std::shared_ptr<const CollisionModel> collision_;
  VecXi nodes_;
  Index num_nodes_ = 0;
  std::vector<char> skip_link_;
  Barrier barrier_;
  mutable RobotData data_;
  mutable PlacedSpheres placed_;
  mutable std::vector<std::vector<PointContact>> near_;  // contacts()' buffers, kept between calls
  mutable std::vector<int> near_links_;
};

}  // namespace pliant
