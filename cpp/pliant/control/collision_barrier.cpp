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

VecX CollisionBarrier::distances(const VecX& theta) const {
  forward_kinematics(*robot_, data_, theta);
  VecX d(collision_->num_pairs());
  collision_->distances(data_, d);
  return d;
}

double CollisionBarrier::value(const VecX&, const VecX& theta) const {
  // the barrier is zero beyond its activation distance: only the near pairs count
  forward_kinematics(*robot_, data_, theta);
  double v = 0.0;
  for (const SphereContact& c : collision_->contacts_within(data_, barrier_.activation)) v += barrier_.value(c.distance.distance);
  return weight_ * v;
}

void CollisionBarrier::active_gradients(const VecX& theta, std::vector<int>& pairs, std::vector<double>& d,
                                        MatX& grads) const {
  forward_kinematics(*robot_, data_, theta);
  const std::vector<SphereContact> near = collision_->contacts_within(data_, barrier_.activation);
  pairs.clear();
  d.clear();
  grads.resize(static_cast<Index>(near.size()), robot_->nq());
  VecX g(robot_->nq());
  for (size_t k = 0; k < near.size(); ++k) {
    pairs.push_back(near[k].pair);
    d.push_back(near[k].distance.distance);
    collision_->pair_gradient(*robot_, data_, near[k].pair, g);
    grads.row(static_cast<Index>(k)) = g.transpose();
  }
}

void CollisionBarrier::add_gradient(const VecX&, const VecX& theta, VecX&, VecX& gtheta) const {
  std::vector<int> pairs;
  std::vector<double> d;
  MatX G;
  active_gradients(theta, pairs, d, G);
  for (size_t k = 0; k < pairs.size(); ++k) gtheta += weight_ * barrier_.derivative(d[k]) * G.row(static_cast<Index>(k)).transpose();
}

void CollisionBarrier::add_theta_hessian(const VecX& theta, MatX& H) const {
  std::vector<int> pairs;
  std::vector<double> d;
  MatX G;
  active_gradients(theta, pairs, d, G);
  for (size_t k = 0; k < pairs.size(); ++k) {
    const auto g = G.row(static_cast<Index>(k));
    H += weight_ * barrier_.second_derivative(d[k]) * g.transpose() * g;
  }
}

}  // namespace pliant
