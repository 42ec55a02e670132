#include "material.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

void Material::validate() const {
  if (!(youngs_modulus > 0.0) || !std::isfinite(youngs_modulus))
    throw_invalid("Material: youngs_modulus must be positive and finite (Pa), got ", youngs_modulus);
  if (!(poisson_ratio > -1.0 && poisson_ratio < 0.5))
    throw_invalid("Material: poisson_ratio must lie in (-1, 0.5), got ", poisson_ratio);
  if (!(density >= 0.0) || !std::isfinite(density))
    throw_invalid("Material: density must be non-negative and finite (kg/m^3), got ", density);
}

}  // namespace pliant
