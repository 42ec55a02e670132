#pragma once
/// @file
/// The model parameters of a scene that calibration fits: the material of each region, grip
/// stiffness and the grips' rigid offsets, with one flat layout shared by the parameter
/// sensitivity and its users.

#include <pliant/common/types.hpp>
#include <pliant/fem/material.hpp>

#include <string>
#include <vector>

namespace pliant {

/// A scene's model parameters (SI units).
struct SceneParameters {
  /// One material per region of the mesh (one for a mesh without regions), region order.
  std::vector<Material> materials{Material{}};
  double grip_stiffness = 0.0;    ///< K (N/m), > 0
  std::vector<Vec3> grip_offsets;  ///< per grip, in the gripper frame (m); see Grip::offset

  /// Flat layout: [E_0 (Pa), nu_0, rho_0 (kg/m^3), E_1, nu_1, rho_1, ..., K (N/m), o_0 (3, m),
  /// o_1 (3, m), ...], size 3 #regions + 1 + 3 #grips; with one region [E, nu, rho, K, o_0, ...].
  VecX to_vector() const;
  /// The inverse of to_vector for `num_grips` grips and `num_regions` regions.
  /// @throws std::invalid_argument for a wrong size.
  static SceneParameters from_vector(ConstRef<VecX> v, Index num_grips, Index num_regions = 1);
  /// Index of K in the flat layout.
  Index grip_stiffness_index() const { return 3 * static_cast<Index>(materials.size()); }
  /// @throws std::invalid_argument naming the bad parameter (no material, a material, K, a
  /// non-finite offset).
  void validate() const;
};

/// Names of the flat layout's entries: youngs_modulus, poisson_ratio, density (with one region;
/// youngs_modulus_<region>, ... for each named region when there are several), grip_stiffness,
/// then grip_offset_<name>_x, _y, _z for each grip name.
std::vector<std::string> scene_parameter_names(const std::vector<std::string>& grip_names,
                                               const std::vector<std::string>& region_names = {});

}  // namespace pliant
