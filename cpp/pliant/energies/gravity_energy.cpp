#include "gravity_energy.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

GravityEnergy::GravityEnergy(const TetMesh& mesh, double density, const Vec3& gravity)
    : GravityEnergy(mesh, std::vector<double>(static_cast<size_t>(mesh.num_regions()), density), gravity) {}

GravityEnergy::GravityEnergy(const TetMesh& mesh, const std::vector<double>& densities, const Vec3& gravity)
    : volumes_(MatX::Zero(mesh.num_nodes(), mesh.num_regions())), gravity_(gravity) {
  if (!gravity.allFinite()) throw_invalid("GravityEnergy: gravity must be finite");
  const auto& T = mesh.tets();
  for (Index e = 0; e < mesh.num_tets(); ++e)
    for (int a = 0; a < 4; ++a) volumes_(T(e, a), mesh.element_regions()[e]) += mesh.rest_volumes()[e] / 4.0;
  set_densities(densities);
}

void GravityEnergy::set_density(double density) {
  set_densities(std::vector<double>(static_cast<size_t>(volumes_.cols()), density));
}

void GravityEnergy::set_densities(const std::vector<double>& densities) {
  PLIANT_CHECK_SIZE(static_cast<Index>(densities.size()), volumes_.cols(),
                    "GravityEnergy: number of densities (one per region of the mesh)");
  for (double rho : densities)
    if (!(rho >= 0.0) || !std::isfinite(rho))
      throw_invalid("GravityEnergy: density must be non-negative and finite, got ", rho);
  densities_ = densities;
  masses_ = volumes_ * Eigen::Map<const VecX>(densities_.data(), static_cast<Index>(densities_.size()));
}

VecX GravityEnergy::density_gradient(Index region) const {
  if (region < 0 || region >= volumes_.cols())
    throw_out_of_range("GravityEnergy.density_gradient: region ", region, " outside [0, ", volumes_.cols(), ")");
  VecX g(3 * volumes_.rows());
  for (Index i = 0; i < volumes_.rows(); ++i) g.segment<3>(3 * i) = -volumes_(i, region) * gravity_;
  return g;
}

double GravityEnergy::value(const VecX& x) const {
  double E = 0.0;
  for (Index i = 0; i < masses_.size(); ++i) E -= masses_[i] * gravity_.dot(x.segment<3>(3 * i));
  return E;
}

void GravityEnergy::add_gradient(const VecX& x, VecX& g) const {
  (void)x;
  for (Index i = 0; i < masses_.size(); ++i) g.segment<3>(3 * i) -= masses_[i] * gravity_;
}

}  // namespace pliant
