#pragma once
/// @file
/// The model parameters of a scene that calibration fits: material, grip stiffness and the grips'
/// rigid offsets, with one flat layout shared by the parameter sensitivity and its users.

#include <pliant/common/types.hpp>
#include <pliant/fem/material.hpp>

#include <string>
#include <vector>

namespace pliant {

/// A scene's model parameters (SI units). The mesh has one material region, so E, nu and rho are
/// one value each.
struct SceneParameters {
  Material material;
  double grip_stiffness = 0.0;    ///< K (N/m), > 0
  std::vector<Vec3> grip_offsets;  ///< per grip, in the gripper frame (m); see Grip::offset

  /// Flat layout: [E (Pa), nu, rho (kg/m^3), K (N/m), o_0 (3, m), o_1 (3, m), ...], size 4 + 3 #grips.
  VecX to_vector() const;
  /// The inverse of to_vector for `num_grips` grips. @throws std::invalid_argument for a wrong size.
  static SceneParameters from_vector(ConstRef<VecX> v, Index num_grips);
  /// @throws std::invalid_argument naming the bad parameter (material, K, a non-finite offset).
  void validate() const;
};

/// Names of the flat layout's entries: youngs_modulus, poisson_ratio, density, grip_stiffness,
/// then grip_offset_<name>_x, _y, _z for each grip name.
std::vector<std::string> scene_parameter_names(const std::vector<std::string>& grip_names);

}  // namespace pliant
