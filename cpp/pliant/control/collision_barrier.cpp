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
  const VecX d = distances(theta);
  double v = 0.0;
  for (Index p = 0; p < d.size(); ++p) v += barrier_.value(d[p]);
  return weight_ * v;
}

void CollisionBarrier::active_gradients(const VecX& theta, std::vector<int>& pairs, std::vector<double>& d,
                                        MatX& grads) const {
  forward_kinematics(*robot_, data_, theta);
  pairs = collision_->pairs_within(data_, barrier_.activation);
  d.clear();
  grads.resize(static_cast<Index>(pairs.size()), robot_->nq());
  Mat3X Ja(3, robot_->nq()), Jb(3, robot_->nq());
  for (size_t k = 0; k < pairs.size(); ++k) {
    const auto [i, j] = collision_->pairs()[static_cast<size_t>(pairs[k])];
    const auto& a = collision_->spheres()[static_cast<size_t>(i)];
    const auto& b = collision_->spheres()[static_cast<size_t>(j)];
    const Vec3 diff = point_position(data_, a.link, a.center) - point_position(data_, b.link, b.center);
    const double len = diff.norm();
    d.push_back(len - a.radius - b.radius);
    const Vec3 n = len > 1e-12 ? Vec3(diff / len) : Vec3::UnitZ();
    point_jacobian(*robot_, data_, a.link, a.center, Ja);
    point_jacobian(*robot_, data_, b.link, b.center, Jb);
    grads.row(static_cast<Index>(k)) = n.transpose() * (Ja - Jb);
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
