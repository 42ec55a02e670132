#pragma once
/// @file
/// Material parameters of the elastic object.

namespace pliant {

/// Compressible neo-Hookean material given by engineering constants (SI units).
/// The defaults describe a soft polyurethane foam like the paper's bar.
struct Material {
  double youngs_modulus = 50e3;  ///< E (Pa), > 0
  double poisson_ratio = 0.3;    ///< nu, in (-1, 0.5)
  double density = 40.0;         ///< rho (kg/m^3), >= 0

  /// Shear modulus mu = E / (2 (1 + nu)) (Pa).
  double mu() const { return youngs_modulus / (2.0 * (1.0 + poisson_ratio)); }
  /// Lame parameter lambda = E nu / ((1 + nu)(1 - 2 nu)) (Pa): small strains reproduce linear elasticity.
  double lame_lambda() const {
    return youngs_modulus * poisson_ratio / ((1.0 + poisson_ratio) * (1.0 - 2.0 * poisson_ratio));
  }
  /// d mu / d nu = -E / (2 (1 + nu)^2) (Pa). (d mu / d E = mu / E: both Lame parameters are linear in E.)
  double dmu_dnu() const { return -youngs_modulus / (2.0 * (1.0 + poisson_ratio) * (1.0 + poisson_ratio)); }
  /// d lambda / d nu = E (1 + 2 nu^2) / ((1 + nu)^2 (1 - 2 nu)^2) (Pa).
  double dlambda_dnu() const {
    const double d = (1.0 + poisson_ratio) * (1.0 - 2.0 * poisson_ratio);
    return youngs_modulus * (1.0 + 2.0 * poisson_ratio * poisson_ratio) / (d * d);
  }
  /// @throws std::invalid_argument naming the bad parameter.
  void validate() const;
};

}  // namespace pliant
