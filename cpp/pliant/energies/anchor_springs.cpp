#include "anchor_springs.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

AnchorSprings::AnchorSprings(Index num_nodes, ConstRef<VecXi> nodes, ConstRef<MatX3> targets, double stiffness)
    : num_nodes_(num_nodes), nodes_(nodes), targets_(targets.rows(), 3), stiffness_(stiffness) {
  if (targets.rows() != nodes.size())
    throw_invalid("AnchorSprings: targets must be (", nodes.size(), ", 3) to match nodes, got (", targets.rows(),
                  ", 3)");
  for (Index k = 0; k < nodes_.size(); ++k)
    if (nodes_[k] < 0 || nodes_[k] >= num_nodes)
      throw_out_of_range("AnchorSprings: node index ", nodes_[k], " (entry ", k, ") outside [0, ", num_nodes, ")");
  set_targets(targets);
  set_stiffness(stiffness);
}

void AnchorSprings::set_targets(ConstRef<MatX3> targets) {
  PLIANT_CHECK_SIZE(targets.rows(), nodes_.size(), "AnchorSprings.set_targets: number of target rows");
  for (Index k = 0; k < targets.rows(); ++k)
    if (!targets.row(k).allFinite())
      throw_invalid("AnchorSprings: target ", k, " (node ", nodes_[k], ") is not finite");
  targets_ = targets;
}

void AnchorSprings::set_stiffness(double stiffness) {
  if (!(stiffness > 0.0) || !std::isfinite(stiffness))
    throw_invalid("AnchorSprings: stiffness must be positive and finite (N/m), got ", stiffness);
  if (stiffness != stiffness_) ++revision_;
  stiffness_ = stiffness;
}

double AnchorSprings::value(const VecX& x) const {
  double E = 0.0;
  for (Index k = 0; k < nodes_.size(); ++k)
    E += (x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose()).squaredNorm();
  return 0.5 * stiffness_ * E;
}

void AnchorSprings::add_gradient(const VecX& x, VecX& g) const {
  for (Index k = 0; k < nodes_.size(); ++k)
    g.segment<3>(3 * nodes_[k]) += stiffness_ * (x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose());
}

VecX AnchorSprings::stiffness_gradient(const VecX& x) const {
  PLIANT_CHECK_SIZE(x.size(), 3 * num_nodes_, "AnchorSprings.stiffness_gradient: size of x");
  VecX g = VecX::Zero(x.size());
  for (Index k = 0; k < nodes_.size(); ++k)
    g.segment<3>(3 * nodes_[k]) += x.segment<3>(3 * nodes_[k]) - targets_.row(k).transpose();
  return g;
}

void AnchorSprings::declare_pattern(BlockAssembler& H) const {
  for (Index k = 0; k < nodes_.size(); ++k) H.declare_block(nodes_[k], nodes_[k]);
}

void AnchorSprings::bind(const BlockAssembler& H) {
  slots_.clear();
  for (Index k = 0; k < nodes_.size(); ++k) slots_.push_back(H.slot(nodes_[k], nodes_[k]));
}

void AnchorSprings::add_hessian(const VecX& x, BlockAssembler& H, bool project_psd) const {
  (void)x;
  (void)project_psd;
  for (const auto& s : slots_) H.add_diagonal(s, stiffness_);
}

}  // namespace pliant
