#include "scene_parameters.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

VecX SceneParameters::to_vector() const {
  const Index r = static_cast<Index>(materials.size());
  VecX v(3 * r + 1 + 3 * static_cast<Index>(grip_offsets.size()));
  for (Index k = 0; k < r; ++k) {
    const Material& m = materials[static_cast<size_t>(k)];
    v.segment<3>(3 * k) << m.youngs_modulus, m.poisson_ratio, m.density;
  }
  v[3 * r] = grip_stiffness;
  for (size_t e = 0; e < grip_offsets.size(); ++e)
    v.segment<3>(3 * r + 1 + 3 * static_cast<Index>(e)) = grip_offsets[e];
  return v;
}

SceneParameters SceneParameters::from_vector(ConstRef<VecX> v, Index num_grips, Index num_regions) {
  if (num_regions < 1) throw_invalid("SceneParameters.from_vector: num_regions must be at least 1, got ", num_regions);
  if (num_grips < 0) throw_invalid("SceneParameters.from_vector: num_grips must be non-negative, got ", num_grips);
  PLIANT_CHECK_SIZE(v.size(), 3 * num_regions + 1 + 3 * num_grips,
                    "SceneParameters.from_vector: size of the parameter vector");
  SceneParameters p;
  p.materials.clear();
  for (Index k = 0; k < num_regions; ++k) p.materials.push_back(Material{v[3 * k], v[3 * k + 1], v[3 * k + 2]});
  p.grip_stiffness = v[3 * num_regions];
  for (Index e = 0; e < num_grips; ++e) p.grip_offsets.emplace_back(v.segment<3>(3 * num_regions + 1 + 3 * e));
  return p;
}

void SceneParameters::validate() const {
  if (materials.empty()) throw_invalid("SceneParameters: no material (one per region of the mesh)");
  for (const Material& m : materials) m.validate();
  if (!(grip_stiffness > 0.0) || !std::isfinite(grip_stiffness))
    throw_invalid("SceneParameters: grip_stiffness must be positive and finite (N/m), got ", grip_stiffness);
  for (size_t e = 0; e < grip_offsets.size(); ++e)
    if (!grip_offsets[e].allFinite()) throw_invalid("SceneParameters: grip offset ", e, " is not finite");
}

std::vector<std::string> scene_parameter_names(const std::vector<std::string>& grip_names,
                                               const std::vector<std::string>& region_names) {
  std::vector<std::string> names;
  if (region_names.size() <= 1) {
    names = {"youngs_modulus", "poisson_ratio", "density"};
  } else {
    for (const std::string& r : region_names)
      for (const char* what : {"youngs_modulus_", "poisson_ratio_", "density_"}) names.push_back(what + r);
  }
  names.push_back("grip_stiffness");
  for (const std::string& g : grip_names)
    for (const char* axis : {"_x", "_y", "_z"}) names.push_back("grip_offset_" + g + axis);
  return names;
}

}  // namespace pliant
