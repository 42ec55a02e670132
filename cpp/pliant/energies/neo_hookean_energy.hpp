#pragma once
/// @file
/// Elastic energy of the tet mesh: sum over elements of V_e Psi(F_e), compressible neo-Hookean.

#include <pliant/energies/energy.hpp>
#include <pliant/fem/material.hpp>
#include <pliant/fem/tet_element.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <memory>
#include <vector>

namespace pliant {

class NeoHookeanEnergy final : public Energy {
 public:
  /// One material for every element. @throws std::invalid_argument for invalid material parameters.
  NeoHookeanEnergy(std::shared_ptr<const TetMesh> mesh, const Material& material);
  /// One material per region of the mesh (TetMesh::element_regions).
  /// @throws std::invalid_argument for a wrong count or invalid parameters.
  NeoHookeanEnergy(std::shared_ptr<const TetMesh> mesh, const std::vector<Material>& materials);

  std::string name() const override { return "neo_hookean"; }
  double value(const VecX& x) const override;
  void add_gradient(const VecX& x, VecX& g) const override;
  void add_hessian(const VecX& x, BlockAssembler& H, bool project_psd) const override;
  void declare_pattern(BlockAssembler& H) const override;
  void bind(const BlockAssembler& H) override;
  /// False, naming the first element, when some element has J <= 0.
  bool is_admissible(const VecX& x, std::string* why) const override;
  std::uint64_t hessian_revision() const override { return revision_; }

  /// Change every region's material (the mesh and pattern stay). @throws std::invalid_argument for invalid parameters.
  void set_material(const Material& material);
  /// Change the material of each region. @throws std::invalid_argument for a wrong count or invalid parameters.
  void set_materials(const std::vector<Material>& materials);
  /// The energy is linear in each region's Lame parameters, E = sum_r mu_r E_mu,r(x) +
  /// lambda_r E_lambda,r(x): adds dE_mu,r/dx to column r of g_mu and dE_lambda,r/dx to column r of
  /// g_lambda (both 3n x #regions, in N/Pa), the derivatives of the gradient with respect to the
  /// regions' mu and lambda. NaN where an element is inverted.
  void add_lame_gradients(const VecX& x, MatX& g_mu, MatX& g_lambda) const;

  /// #T deformation gradient determinants J at x.
  VecX volume_ratios(const VecX& x) const;
  /// #T x 9 first Piola-Kirchhoff stresses (Pa), each row vec(P) column-major.
  MatX stresses(const VecX& x) const;
  /// Element energy E_e = V_e Psi(F_e) (J), its gradient (12) and Hessian (12 x 12).
  double element_energy(Index e, const VecX& x, Vec12* grad, Mat12* hess, bool project_psd) const;

  /// The first region's material (the only one of a mesh without regions).
  const Material& material() const { return materials_.front(); }
  /// One material per region.
  const std::vector<Material>& materials() const { return materials_; }
  const TetMesh& mesh() const { return *mesh_; }

 private:
  Mat3 deformation_gradient(Index e, const VecX& x) const;
  std::shared_ptr<const TetMesh> mesh_;
  std::vector<Material> materials_;
  std::vector<double> mu_, lambda_;  // per region
  std::uint64_t revision_ = 0;
  std::vector<TetRestShape> shapes_;
  std::vector<std::array<BlockSlot, 10>> slots_;  // the 10 blocks (p <= q in global order)
  std::vector<std::array<std::array<int, 2>, 10>> slot_nodes_;  // local (p, q) of each block
};

}  // namespace pliant
