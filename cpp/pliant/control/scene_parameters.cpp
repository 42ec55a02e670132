#include "scene_parameters.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

VecX SceneParameters::to_vector() const {
  VecX v(4 + 3 * static_cast<Index>(grip_offsets.size()));
  v.head<4>() << material.youngs_modulus, material.poisson_ratio, material.density, grip_stiffness;
  for (size_t e = 0; e < grip_offsets.size(); ++e) v.segment<3>(4 + 3 * static_cast<Index>(e)) = grip_offsets[e];
  return v;
}

SceneParameters SceneParameters::from_vector(ConstRef<VecX> v, Index num_grips) {
  PLIANT_CHECK_SIZE(v.size(), 4 + 3 * num_grips, "SceneParameters.from_vector: size of the parameter vector");
  SceneParameters p;
  p.material = Material{v[0], v[1], v[2]};
  p.grip_stiffness = v[3];
  for (Index e = 0; e < num_grips; ++e) p.grip_offsets.emplace_back(v.segment<3>(4 + 3 * e));
  return p;
}

void SceneParameters::validate() const {
  material.validate();
  if (!(grip_stiffness > 0.0) || !std::isfinite(grip_stiffness))
    throw_invalid("SceneParameters: grip_stiffness must be positive and finite (N/m), got ", grip_stiffness);
  for (size_t e = 0; e < grip_offsets.size(); ++e)
    if (!grip_offsets[e].allFinite()) throw_invalid("SceneParameters: grip offset ", e, " is not finite");
}

std::vector<std::string> scene_parameter_names(const std::vector<std::string>& grip_names) {
  std::vector<std::string> names{"youngs_modulus", "poisson_ratio", "density", "grip_stiffness"};
  for (const std::string& g : grip_names)
    for (const char* axis : {"_x", "_y", "_z"}) names.push_back("grip_offset_" + g + axis);
  return names;
}

}  // namespace pliant
