#pragma once
/// @file
/// The statics problem: the mesh and the sum of its energy terms, with one Hessian pattern.

#include <pliant/energies/energy.hpp>
#include <pliant/linalg/block_assembler.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <memory>
#include <vector>

namespace pliant {

/// Total energy E(x) = sum of terms over the nodes of one mesh. The Hessian pattern is the union
/// of the terms' patterns, built the first time it is needed and rebuilt only when a term is added.
class StaticsProblem {
 public:
  explicit StaticsProblem(std::shared_ptr<const TetMesh> mesh);

  /// Add a term. Adding after the pattern was built rebuilds it (and the solver re-analyses).
  void add_energy(std::shared_ptr<Energy> energy);
  const std::vector<std::shared_ptr<Energy>>& energies() const { return energies_; }
  const TetMesh& mesh() const { return *mesh_; }
  std::shared_ptr<const TetMesh> mesh_ptr() const { return mesh_; }
  Index num_dofs() const { return 3 * mesh_->num_nodes(); }

  /// Total energy (J); +infinity where some term is undefined (an inverted element).
  double value(const VecX& x) const;
  /// dE/dx (N), size 3n; all NaN where some term is undefined (an inverted element).
  VecX gradient(const VecX& x) const;
  /// Assemble d2E/dx2 into the frozen pattern and return it (upper triangle).
  const BlockAssembler& assemble_hessian(const VecX& x, bool project_psd);
  /// True when every term accepts x; otherwise *why names the first problem.
  bool is_admissible(const VecX& x, std::string* why) const;

  /// The pattern (built on first call).
  BlockAssembler& assembler();
  /// Incremented whenever the pattern is rebuilt.
  int pattern_version() const { return pattern_version_; }
  /// Changes whenever a term's Hessian-affecting parameters change, or terms are added.
  std::uint64_t hessian_revision() const;

  /// The force that tolerances are relative to (N): the total weight of the object when a
  /// gravity term is present, else E h^2 of the stiffest elastic term (the force that strains
  /// one element of size h by 100%), else 1 N.
  double reference_force() const;

 private:
  std::shared_ptr<const TetMesh> mesh_;
  std::vector<std::shared_ptr<Energy>> energies_;
  std::unique_ptr<BlockAssembler> assembler_;
  int pattern_version_ = 0;
};

}  // namespace pliant
