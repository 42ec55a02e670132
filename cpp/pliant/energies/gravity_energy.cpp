#include "gravity_energy.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

GravityEnergy::GravityEnergy(const TetMesh& mesh, double density, const Vec3& gravity)
    : volumes_(VecX::Zero(mesh.num_nodes())), gravity_(gravity) {
  if (!gravity.allFinite()) throw_invalid("GravityEnergy: gravity must be finite");
  const auto& T = mesh.tets();
  for (Index e = 0; e < mesh.num_tets(); ++e)
    for (int a = 0; a < 4; ++a) volumes_[T(e, a)] += mesh.rest_volumes()[e] / 4.0;
  set_density(density);
}

void GravityEnergy::set_density(double density) {
  if (!(density >= 0.0) || !std::isfinite(density))
    throw_invalid("GravityEnergy: density must be non-negative and finite, got ", density);
  density_ = density;
  masses_ = density * volumes_;
}

VecX GravityEnergy::density_gradient() const {
  VecX g(3 * volumes_.size());
  for (Index i = 0; i < volumes_.size(); ++i) g.segment<3>(3 * i) = -volumes_[i] * gravity_;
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
