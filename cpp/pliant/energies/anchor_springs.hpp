#pragma once
/// @file
/// Zero-length springs pulling chosen nodes toward target points: E = K/2 sum_k |x_{i_k} - t_k|^2.
/// The grip energy drives the same kind of springs from forward kinematics.

#include <pliant/energies/energy.hpp>

namespace pliant {

class AnchorSprings final : public Energy {
 public:
  /// @param[in] num_nodes #V of the mesh.
  /// @param[in] nodes k anchored node indices in [0, #V) (a node may appear more than once).
  /// @param[in] targets k x 3 target points (m), finite.
  /// @param[in] stiffness K (N/m), > 0.
  /// @throws std::invalid_argument / std::out_of_range naming the bad argument.
  AnchorSprings(Index num_nodes, ConstRef<VecXi> nodes, ConstRef<MatX3> targets, double stiffness);

  std::string name() const override { return "anchor_springs"; }
  double value(const VecX& x) const override;
  void add_gradient(const VecX& x, VecX& g) const override;
  void add_hessian(const VecX& x, BlockAssembler& H, bool project_psd) const override;
  void declare_pattern(BlockAssembler& H) const override;
  void bind(const BlockAssembler& H) override;

  /// Move the targets (k x 3, m); the pattern is unchanged, so this is cheap between solves.
  void set_targets(ConstRef<MatX3> targets);
  /// Change K (N/m), > 0.
  void set_stiffness(double stiffness);

  std::uint64_t hessian_revision() const override { return revision_; }
  /// d(dE/dx)/dK: x_i - t_k at each anchored node (size 3n, m), the gradient per unit stiffness.
  VecX stiffness_gradient(const VecX& x) const;

  const VecXi& nodes() const { return nodes_; }
  const MatX3& targets() const { return targets_; }
  double stiffness() const { return stiffness_; }

 private:
  Index num_nodes_;
  VecXi nodes_;
  MatX3 targets_;
  double stiffness_;
  std::uint64_t revision_ = 0;
  std::vector<BlockSlot> slots_;
};

}  // namespace pliant
