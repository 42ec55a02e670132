#pragma once
/// @file
/// Gravitational potential with lumped nodal masses: E = -sum_i m_i g . x_i.

#include <pliant/energies/energy.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <vector>

namespace pliant {

class GravityEnergy final : public Energy {
 public:
  /// Nodal masses m_i = sum over incident tets of rho V_e / 4.
  /// @param[in] density rho (kg/m^3), >= 0. @param[in] gravity acceleration vector (m/s^2).
  GravityEnergy(const TetMesh& mesh, double density, const Vec3& gravity);
  /// One density per region of the mesh (TetMesh::element_regions), kg/m^3.
  /// @throws std::invalid_argument for a wrong count or a negative or non-finite density.
  GravityEnergy(const TetMesh& mesh, const std::vector<double>& densities, const Vec3& gravity);

  std::string name() const override { return "gravity"; }
  double value(const VecX& x) const override;
  void add_gradient(const VecX& x, VecX& g) const override;
  void add_hessian(const VecX&, BlockAssembler&, bool) const override {}
  void declare_pattern(BlockAssembler&) const override {}
  void bind(const BlockAssembler&) override {}

  /// #V nodal masses (kg).
  const VecX& nodal_masses() const { return masses_; }
  /// #V lumped nodal volumes (m^3), all regions together.
  VecX nodal_volumes() const { return volumes_.rowwise().sum(); }
  /// Change every region's rho (kg/m^3), >= 0. The Hessian (zero) is unchanged.
  void set_density(double density);
  /// Change each region's rho (kg/m^3), >= 0.
  void set_densities(const std::vector<double>& densities);
  /// The first region's density (the only one of a mesh without regions).
  double density() const { return densities_.front(); }
  const std::vector<double>& densities() const { return densities_; }
  /// d(dE/dx)/d rho_r = -v_ir g per node (size 3n, N per kg/m^3): the gradient per unit density
  /// of region r, v_ir the node's lumped volume in that region.
  VecX density_gradient(Index region = 0) const;
  const Vec3& gravity() const { return gravity_; }
  /// Total weight |g| sum m_i (N).
  double weight() const { return masses_.sum() * gravity_.norm(); }

 private:
  MatX volumes_;  // #V x #regions lumped nodal volumes (m^3): m_i = sum_r rho_r v_ir
  VecX masses_;
  Vec3 gravity_;
  std::vector<double> densities_;
};

}  // namespace pliant
