#include "collision_barrier.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {

CollisionBarrier::CollisionBarrier(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const CollisionModel> collision,
                                   const Barrier& barrier)
    : robot_(std::move(robot)), collision_(std::move(collision)), barrier_(barrier), data_(*robot_) {
  if (!collision_) throw_invalid("CollisionBarrier: collision model is null");
  if (!(barrier.smoothing > 0.0) || !(barrier.stiffness >= 0.0))
    throw_invalid("CollisionBarrier: barrier needs smoothing > 0 and stiffness >= 0");
}

void CollisionBarrier::place_robot(const VecX& theta) const {
  if (placed_at_.size() == theta.size() && placed_at_ == theta) return;
  forward_kinematics(*robot_, data_, theta);
  placed_at_ = theta;
}

VecX CollisionBarrier::distances(const VecX& theta) const {
  place_robot(theta);
  VecX d(collision_->num_pairs());
  collision_->distances(data_, d);
  return d;
}

const CollisionBarrier::Active& CollisionBarrier::active_at(const VecX& theta, bool gradients) const {
  // (the barrier can be changed in place through the bindings: its activation is part of the key)
  if (!(active_.theta.size() == theta.size() && active_.theta == theta && active_.activation == barrier_.activation)) {
    place_robot(theta);
    // the barrier is zero beyond its activation distance: only the near pairs count
    active_.near = collision_->contacts_within(data_, barrier_.activation);
    active_.theta = theta;
    active_.activation = barrier_.activation;
    active_.has_gradients = false;
  }
  if (gradients && !active_.has_gradients) {
    place_robot(theta);
    active_.gradients.resize(static_cast<Index>(active_.near.size()), robot_->nq());
    VecX g(robot_->nq());
    for (size_t k = 0; k < active_.near.size(); ++k) {
      collision_->pair_gradient(*robot_, data_, active_.near[k].pair, g);
      active_.gradients.row(static_cast<Index>(k)) = g.transpose();
    }
    active_.has_gradients = true;
  }
  return active_;
}

double CollisionBarrier::value(const VecX&, const VecX& theta) const {
  double v = 0.0;
  for (const SphereContact& c : active_at(theta, false).near) v += barrier_.value(c.distance.distance);
  return weight_ * v;
}

void CollisionBarrier::add_gradient(const VecX&, const VecX& theta, VecX&, VecX& gtheta) const {
  const Active& a = active_at(theta, true);
  for (size_t k = 0; k < a.near.size(); ++k)
    gtheta += weight_ * barrier_.derivative(a.near[k].distance.distance) * a.gradients.row(static_cast<Index>(k)).transpose();
}

void CollisionBarrier::add_theta_hessian(const VecX& theta, MatX& H) const {
  const Active& a = active_at(theta, true);
  for (size_t k = 0; k < a.near.size(); ++k) {
    const auto g = a.gradients.row(static_cast<Index>(k));
    H += weight_ * barrier_.second_derivative(a.near[k].distance.distance) * g.transpose() * g;
  }
}

}  // namespace pliant
