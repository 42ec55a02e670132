#include "node_targets.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>
#include <set>

namespace pliant {

NodeTargets::NodeTargets(Index num_nodes, ConstRef<VecXi> nodes, ConstRef<MatX3> targets, double weight)
    : num_nodes_(num_nodes) {
  set_weight(weight);
  set(nodes, targets);
}

void NodeTargets::set(ConstRef<VecXi> nodes, ConstRef<MatX3> targets) {
  PLIANT_CHECK_SIZE(targets.rows(), nodes.size(), "NodeTargets: rows of targets (one per node)");
  std::set<Index> seen;
  for (Index k = 0; k < nodes.size(); ++k) {
    if (nodes[k] < 0 || nodes[k] >= num_nodes_)
      throw_out_of_range("NodeTargets: node index ", nodes[k], " outside [0, ", num_nodes_, ")");
    if (!seen.insert(nodes[k]).second) throw_invalid("NodeTargets: node ", nodes[k], " has two targets");
    if (!targets.row(k).allFinite())
      throw_invalid("NodeTargets: the target of node ", nodes[k], " is not finite (", targets(k, 0), ", ",
                    targets(k, 1), ", ", targets(k, 2), ")");
  }
  nodes_ = nodes;
  targets_ = targets;
}

double NodeTargets::value(const VecX& x, const VecX&) const {
  double v = 0.0;
  for (Index k = 0; k < nodes_.size(); ++k) v += (x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose()).squaredNorm();
  return 0.5 * weight_ * v;
}

void NodeTargets::add_gradient(const VecX& x, const VecX&, VecX& gx, VecX&) const {
  for (Index k = 0; k < nodes_.size(); ++k)
    gx.segment<3>(3 * nodes_[k]) += weight_ * (x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose());
}

void NodeTargets::residuals(const VecX& x, const VecX&, Eigen::Ref<VecX> r) const {
  const double s = std::sqrt(weight_);
  for (Index k = 0; k < nodes_.size(); ++k)
    r.segment<3>(3 * k) = s * (x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose());
}

void NodeTargets::residual_jacobian(const VecX&, const VecX&, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const {
  const double s = std::sqrt(weight_);
  for (Index k = 0; k < nodes_.size(); ++k) J.middleRows<3>(3 * k) = s * dx_dtheta.middleRows<3>(3 * nodes_[k]);
}

void NodeTargets::target_distances(const VecX& x, std::vector<double>& out) const {
  for (Index k = 0; k < nodes_.size(); ++k) out.push_back((x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose()).norm());
}

}  // namespace pliant
