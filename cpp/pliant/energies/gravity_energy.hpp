#pragma once
/// @file
/// Gravitational potential with lumped nodal masses: E = -sum_i m_i g . x_i.

#include <pliant/energies/energy.hpp>
#include <pliant/mesh/tet_mesh.hpp>

namespace pliant {

class GravityEnergy final : public Energy {
 public:
  /// Nodal masses m_i = sum over incident tets of rho V_e / 4.
  /// @param[in] density rho (kg/m^3), >= 0. @param[in] gravity acceleration vector (m/s^2).
  GravityEnergy(const TetMesh& mesh, double density, const Vec3& gravity);

  std::string name() const override { return "gravity"; }
  double value(const VecX& x) const override;
  void add_gradient(const VecX& x, VecX& g) const override;
  void add_hessian(const VecX&, BlockAssembler&, bool) const override {}
  void declare_pattern(BlockAssembler&) const override {}
  void bind(const BlockAssembler&) override {}

  /// #V nodal masses (kg).
  const VecX& nodal_masses() const { return masses_; }
  /// #V nodal masses per unit density (m^3): the lumped nodal volumes, m_i = rho v_i.
  const VecX& nodal_volumes() const { return volumes_; }
  /// Change rho (kg/m^3), >= 0. The Hessian (zero) is unchanged.
  void set_density(double density);
  double density() const { return density_; }
  /// d(dE/dx)/d rho = -v_i g per node (size 3n, N per kg/m^3): the gradient per unit density.
  VecX density_gradient() const;
  const Vec3& gravity() const { return gravity_; }
  /// Total weight |g| sum m_i (N).
  double weight() const { return masses_.sum() * gravity_.norm(); }

 private:
  VecX volumes_, masses_;
  Vec3 gravity_;
  double density_ = 0.0;
};

}  // namespace pliant
