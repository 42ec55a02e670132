#pragma once
/// @file
/// Node targets: O = w/2 sum_{i in S} |x_i - x'_i|^2 (the paper's shape objective).

#include <pliant/control/objective.hpp>

namespace pliant {

class NodeTargets final : public ObjectiveTerm {
 public:
  /// @param[in] num_nodes #V. @param[in] nodes k distinct indices. @param[in] targets k x 3 (m), finite.
  /// @throws std::invalid_argument / std::out_of_range naming the bad entry.
  NodeTargets(Index num_nodes, ConstRef<VecXi> nodes, ConstRef<MatX3> targets, double weight = 1.0);

  std::string name() const override { return "node_targets"; }
  bool depends_on_x() const override { return true; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  Index num_residuals() const override { return 3 * nodes_.size(); }
  void residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const override;
  void residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const override;
  void target_distances(const VecX& x, std::vector<double>& out) const override;

  /// Replace nodes and targets (a term may hold none: then it contributes nothing).
  void set(ConstRef<VecXi> nodes, ConstRef<MatX3> targets);
  const VecXi& nodes() const { return nodes_; }
  const MatX3& targets() const { return targets_; }

 private:
  Index num_nodes_;
  VecXi nodes_;
  MatX3 targets_;
};

}  // namespace pliant
