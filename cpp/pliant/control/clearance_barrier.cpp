#include "clearance_barrier.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

ClearanceBarrier::ClearanceBarrier(std::shared_ptr<const RobotModel> robot, std::shared_ptr<const CollisionModel> collision,
                                   ConstRef<VecXi> nodes, Index num_nodes, const std::vector<int>& grip_links,
                                   const Barrier& barrier)
    : robot_(std::move(robot)), collision_(std::move(collision)), nodes_(nodes), num_nodes_(num_nodes),
      barrier_(barrier), data_(*robot_) {
  if (!collision_) throw_invalid("ClearanceBarrier: collision model is null");
  if (!(barrier.smoothing > 0.0) || !(barrier.stiffness >= 0.0))
    throw_invalid("ClearanceBarrier: barrier needs smoothing > 0 and stiffness >= 0");
  for (Index k = 0; k < nodes_.size(); ++k)
    if (nodes_[k] < 0 || nodes_[k] >= num_nodes_)
      throw_invalid("ClearanceBarrier: node ", nodes_[k], " outside [0, ", num_nodes_, ")");
  skip_link_.assign(static_cast<size_t>(robot_->num_links()), 0);
  const auto& body = collision_->body_of_link();
  for (int g : grip_links) {
    if (g < 0 || g >= robot_->num_links())
      throw_invalid("ClearanceBarrier: grip link ", g, " outside [0, ", robot_->num_links(), ")");
    for (size_t l = 0; l < body.size(); ++l)
      if (body[l] == body[static_cast<size_t>(g)]) skip_link_[l] = 1;
  }
}

const std::vector<std::vector<PointContact>>& ClearanceBarrier::contacts(const VecX& x, const VecX& theta,
                                                                        double margin) const {
  PLIANT_CHECK_SIZE(x.size(), 3 * num_nodes_, "ClearanceBarrier: size of x");
  forward_kinematics(*robot_, data_, theta);
  collision_->place(data_, placed_);
  near_.resize(static_cast<size_t>(nodes_.size()));
  for (auto& node : near_) node.clear();
  if (nodes_.size() == 0) return near_;
  // the links near the nodes' bounding box, once: most of the robot is far from the whole object
  Vec3 lo = x.segment<3>(3 * nodes_[0]), hi = lo;
  for (Index k = 1; k < nodes_.size(); ++k) {
    lo = lo.cwiseMin(x.segment<3>(3 * nodes_[k]));
    hi = hi.cwiseMax(x.segment<3>(3 * nodes_[k]));
  }
  collision_->links_near_box(placed_, lo, hi, margin, skip_link_, near_links_);
  if (near_links_.empty()) return near_;
  for (Index k = 0; k < nodes_.size(); ++k)
    collision_->spheres_near_point_on(placed_, x.segment<3>(3 * nodes_[k]), margin, near_links_, near_[static_cast<size_t>(k)]);
  return near_;
}

double ClearanceBarrier::value(const VecX& x, const VecX& theta) const {
  const auto& near = contacts(x, theta, barrier_.activation);
  double v = 0.0;
  for (const auto& node : near)
    for (const PointContact& c : node) v += barrier_.value(c.distance.distance);
  return weight_ * v;
}

void ClearanceBarrier::add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const {
  const auto& near = contacts(x, theta, barrier_.activation);
  Mat3X Js(3, robot_->nq());
  for (Index k = 0; k < nodes_.size(); ++k)
    for (const PointContact& c : near[static_cast<size_t>(k)]) {
      // dg/dx_i = n, dg/dtheta = -n^T J_s (the sphere's centre moves with its link)
      const double db = weight_ * barrier_.derivative(c.distance.distance);
      const Vec3& n = c.distance.normal;
      gx.segment<3>(3 * nodes_[k]) += db * n;
      const CollisionSphere& s = collision_->spheres()[static_cast<size_t>(c.sphere)];
      point_jacobian(*robot_, data_, s.link, s.center, Js);
      gtheta -= db * Js.transpose() * n;
    }
}

void ClearanceBarrier::residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const {
  PLIANT_CHECK_SIZE(r.size(), nodes_.size(), "ClearanceBarrier.residuals: size of r");
  const auto& near = contacts(x, theta, barrier_.activation);
  for (Index k = 0; k < nodes_.size(); ++k) {
    double b = 0.0;
    for (const PointContact& c : near[static_cast<size_t>(k)]) b += barrier_.value(c.distance.distance);
    r[k] = std::sqrt(2.0 * weight_ * b);
  }
}

void ClearanceBarrier::residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const {
  PLIANT_CHECK_SIZE(J.rows(), nodes_.size(), "ClearanceBarrier.residual_jacobian: rows of J");
  PLIANT_CHECK_SIZE(J.cols(), robot_->nq(), "ClearanceBarrier.residual_jacobian: columns of J");
  PLIANT_CHECK_SIZE(dx_dtheta.rows(), 3 * num_nodes_, "ClearanceBarrier.residual_jacobian: rows of dx_dtheta");
  const auto& near = contacts(x, theta, barrier_.activation);
  J.setZero();
  Mat3X Js(3, robot_->nq());
  for (Index k = 0; k < nodes_.size(); ++k) {
    const auto& node = near[static_cast<size_t>(k)];
    double b = 0.0;
    for (const PointContact& c : node) b += barrier_.value(c.distance.distance);
    const double r = std::sqrt(2.0 * weight_ * b);
    if (!(r > 0.0)) continue;  // no active sphere: the residual is flat (its limit as r -> 0)
    for (const PointContact& c : node) {
      const double db = weight_ * barrier_.derivative(c.distance.distance) / r;
      const Vec3& n = c.distance.normal;
      const CollisionSphere& s = collision_->spheres()[static_cast<size_t>(c.sphere)];
      point_jacobian(*robot_, data_, s.link, s.center, Js);
      J.row(k) += db * (n.transpose() * (dx_dtheta.middleRows<3>(3 * nodes_[k]) - Js));
    }
  }
}

Clearance ClearanceBarrier::clearance(const VecX& x, const VecX& theta) const {
  PLIANT_CHECK_SIZE(x.size(), 3 * num_nodes_, "ClearanceBarrier: size of x");
  forward_kinematics(*robot_, data_, theta);
  collision_->place(data_, placed_);
  // the closest pair so far bounds the search for the next node's: only nearer spheres are
  // collected (the first strict minimum in node and sphere order, as a search over all pairs)
  Clearance out;
  std::vector<PointContact> near;
  for (Index k = 0; k < nodes_.size(); ++k) {
    near.clear();
    collision_->spheres_near_point(placed_, x.segment<3>(3 * nodes_[k]), out.distance, skip_link_, near);
    for (const PointContact& c : near)
      if (c.distance.distance < out.distance) {
        out.distance = c.distance.distance;
        out.node = static_cast<int>(nodes_[k]);
        out.link = collision_->spheres()[static_cast<size_t>(c.sphere)].link;
      }
  }
  return out;
}

}  // namespace pliant
