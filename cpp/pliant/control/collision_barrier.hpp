#pragma once
/// @file
/// Self-collision as soft barriers on the sphere-pair distances: O = sum_p b(d_p(theta)).

#include <pliant/control/barrier.hpp>
#include <pliant/control/objective.hpp>
#include <pliant/kinematics/collision_model.hpp>

#include <memory>

namespace pliant {

class CollisionBarrier final : public ObjectiveTerm {
 public:
  /// Default barrier: active below 5 mm between spheres. Holds its own FK workspace: one term per thread.
  CollisionBarrier(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const CollisionModel> collision,
                   const Barrier& barrier = default_barrier());
  // Active within 5 mm: the fitted spheres reach up to 9.5 mm beyond the link surfaces (and hold
  // 99 % of each within 5 mm), so the real surfaces are typically 5-24 mm apart when it starts;
  // 1 cm would engage it at the wrist (gripper against forearm, 10.1 mm) in the reference pose.
  static Barrier default_barrier() { return Barrier{1e4, 0.005, 0.0025}; }

  std::string name() const override { return "collision_barrier"; }
  bool depends_on_x() const override { return false; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  void add_theta_hessian(const VecX& theta, MatX& H) const override;
  /// Signed distances of all pairs at theta (m).
  VecX distances(const VecX& theta) const;
  const CollisionModel& collision() const { return *collision_; }
  const Barrier& barrier() const { return barrier_; }

 private:
  // The pairs within the activation distance at theta, and (gradients) the gradient of each
  // one's distance in its row: kept for the last theta and activation, which an optimizer asks about up to three
  // times (a trial's value, then the gradient and the Hessian once it is accepted).
  struct Active {
    VecX theta;
    double activation = 0.0;  // the barrier's, when they were found
    std::vector<SphereContact> near;
    bool has_gradients = false;
    MatX gradients;
  };
  const Active& active_at(const VecX& theta, bool gradients) const;
  void place_robot(const VecX& theta) const;
  std::shared_ptr<const RobotModel> robot_;
  std::shared_ptr<const CollisionModel> collision_;
  Barrier barrier_;
  mutable RobotData data_;
  mutable VecX placed_at_;  // the theta data_ holds the kinematics of
  mutable Active active_;
};

}  // namespace pliant
