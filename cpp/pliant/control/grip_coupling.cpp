#include "grip_coupling.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {

GripCoupling::GripCoupling(std::shared_ptr<const RobotModel> robot, Index num_nodes, double stiffness)
    : robot_(std::move(robot)), num_nodes_(num_nodes), stiffness_(0.0), data_(*robot_),
      gripped_(static_cast<size_t>(num_nodes), 0) {
  set_stiffness(stiffness);
  theta_ = VecX::Zero(robot_->nq());
}

void GripCoupling::add_grip(const std::string& name, int link, ConstRef<VecXi> nodes, ConstRef<MatX3> rest_positions,
                            ConstRef<VecX> theta0) {
  if (springs_) throw std::logic_error("GripCoupling.add_grip: grips are frozen once springs() was used");
  if (link < 0 || link >= robot_->num_links())
    throw_out_of_range("GripCoupling.add_grip: link index ", link, " outside [0, ", robot_->num_links(), ")");
  if (nodes.size() == 0) throw_invalid("GripCoupling.add_grip: grip '", name, "' holds no nodes");
  PLIANT_CHECK_SIZE(rest_positions.rows(), nodes.size(), "GripCoupling.add_grip: rows of rest_positions");
  std::vector<char> mine(static_cast<size_t>(num_nodes_), 0);
  for (Index k = 0; k < nodes.size(); ++k) {
    if (nodes[k] < 0 || nodes[k] >= num_nodes_)
      throw_out_of_range("GripCoupling.add_grip: node ", nodes[k], " outside [0, ", num_nodes_, ")");
    if (gripped_[static_cast<size_t>(nodes[k])] || mine[static_cast<size_t>(nodes[k])])
      throw_invalid("GripCoupling.add_grip: node ", nodes[k], " is already gripped (grip '", name, "')");
    mine[static_cast<size_t>(nodes[k])] = 1;
  }
  // marked only once the whole grip is valid, so a rejected grip leaves nothing behind
  forward_kinematics(*robot_, data_, theta0);
  const Eigen::Isometry3d inv = data_.link_poses[static_cast<size_t>(link)].inverse();
  Grip g;
  g.name = name;
  g.link = link;
  g.nodes = nodes;
  g.local.resize(nodes.size(), 3);
  for (Index k = 0; k < nodes.size(); ++k) g.local.row(k) = (inv * rest_positions.row(k).transpose()).transpose();
  grips_.push_back(std::move(g));
  for (Index k = 0; k < nodes.size(); ++k) gripped_[static_cast<size_t>(nodes[k])] = 1;
}

std::shared_ptr<AnchorSprings> GripCoupling::springs() {
  if (!springs_) {
    if (grips_.empty()) throw std::logic_error("GripCoupling.springs: no grips");
    Index total = 0;
    for (const auto& g : grips_) total += g.nodes.size();
    all_nodes_.resize(total);
    targets_.resize(total, 3);
    Index row = 0;
    for (const auto& g : grips_) {
      all_nodes_.segment(row, g.nodes.size()) = g.nodes;
      row += g.nodes.size();
    }
    springs_ = std::make_shared<AnchorSprings>(num_nodes_, all_nodes_, MatX3::Zero(total, 3), stiffness_);
    set_theta(theta_);
  }
  return springs_;
}

void GripCoupling::set_theta(ConstRef<VecX> theta) {
  forward_kinematics(*robot_, data_, theta);  // checks size and finiteness
  theta_ = theta;
  if (!springs_) return;  // targets are laid out when springs() freezes the grips
  Index row = 0;
  for (const auto& g : grips_) {
    const Eigen::Isometry3d& T = data_.link_poses[static_cast<size_t>(g.link)];
    for (Index k = 0; k < g.nodes.size(); ++k, ++row) targets_.row(row) = (T * g.held_point(k)).transpose();
  }
  if (springs_) springs_->set_targets(targets_);
}

MatX GripCoupling::force_theta_jacobian() const {
  const double K = stiffness();
  MatX D = MatX::Zero(3 * num_nodes_, robot_->nq());
  Mat3X J(3, robot_->nq());
  for (const auto& g : grips_)
    for (Index k = 0; k < g.nodes.size(); ++k) {
      point_jacobian(*robot_, data_, g.link, g.held_point(k), J);
      D.middleRows<3>(3 * g.nodes[k]) = K * J;
    }
  return D;
}

VecX GripCoupling::force_theta_jacobian_transpose_times(const VecX& lambda) const {
  const double K = stiffness();
  VecX out = VecX::Zero(robot_->nq());
  Mat3X J(3, robot_->nq());
  for (const auto& g : grips_)
    for (Index k = 0; k < g.nodes.size(); ++k) {
      point_jacobian(*robot_, data_, g.link, g.held_point(k), J);
      out.noalias() += K * (J.transpose() * lambda.segment<3>(3 * g.nodes[k]));
    }
  return out;
}

MatX GripCoupling::force_offset_jacobian() const {
  const double K = stiffness();
  MatX D = MatX::Zero(3 * num_nodes_, 3 * static_cast<Index>(grips_.size()));
  for (size_t e = 0; e < grips_.size(); ++e) {
    const Grip& g = grips_[e];
    const Mat3 R = data_.link_poses[static_cast<size_t>(g.link)].linear();
    for (Index k = 0; k < g.nodes.size(); ++k) D.block<3, 3>(3 * g.nodes[k], 3 * static_cast<Index>(e)) = K * R;
  }
  return D;
}

VecX GripCoupling::force_stiffness_derivative(const VecX& x) const {
  if (!springs_) throw std::logic_error("GripCoupling.force_stiffness_derivative: the springs do not exist yet");
  return -springs_->stiffness_gradient(x);
}

void GripCoupling::set_offset(Index grip, const Vec3& offset) {
  if (grip < 0 || grip >= static_cast<Index>(grips_.size()))
    throw_out_of_range("GripCoupling.set_offset: grip index ", grip, " outside [0, ", grips_.size(), ")");
  if (!offset.allFinite()) throw_invalid("GripCoupling.set_offset: the offset of grip '", grips_[static_cast<size_t>(grip)].name, "' is not finite");
  grips_[static_cast<size_t>(grip)].offset = offset;
  if (springs_) set_theta(theta_);  // lay the targets out again
}

void GripCoupling::set_stiffness(double stiffness) {
  if (!(stiffness > 0.0) || !std::isfinite(stiffness))
    throw_invalid("GripCoupling: stiffness must be positive and finite (N/m), got ", stiffness);
  stiffness_ = stiffness;
  if (springs_) springs_->set_stiffness(stiffness);
}

}  // namespace pliant
