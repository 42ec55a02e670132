#include "statics_problem.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>

#include <cmath>
#include <limits>

namespace pliant {

StaticsProblem::StaticsProblem(std::shared_ptr<const TetMesh> mesh) : mesh_(std::move(mesh)) {
  if (!mesh_) throw_invalid("StaticsProblem: mesh is null");
}

void StaticsProblem::add_energy(std::shared_ptr<Energy> energy) {
  if (!energy) throw_invalid("StaticsProblem.add_energy: energy is null");
  energies_.push_back(std::move(energy));
  assembler_.reset();  // rebuilt lazily with the new term's blocks
}

BlockAssembler& StaticsProblem::assembler() {
  if (!assembler_) {
    assembler_ = std::make_unique<BlockAssembler>(mesh_->num_nodes());
    for (const auto& e : energies_) e->declare_pattern(*assembler_);
    assembler_->finalize();
    for (const auto& e : energies_) e->bind(*assembler_);
    ++pattern_version_;
  }
  return *assembler_;
}

std::uint64_t StaticsProblem::hessian_revision() const {
  std::uint64_t r = static_cast<std::uint64_t>(energies_.size()) << 40;
  for (const auto& e : energies_) r += e->hessian_revision();
  return r;
}

double StaticsProblem::value(const VecX& x) const {
  double E = 0.0;
  for (const auto& e : energies_) {
    E += e->value(x);
    if (!std::isfinite(E)) return std::numeric_limits<double>::infinity();
  }
  return E;
}

VecX StaticsProblem::gradient(const VecX& x) const {
  VecX g = VecX::Zero(num_dofs());
  for (const auto& e : energies_) e->add_gradient(x, g);
  return g;
}

const BlockAssembler& StaticsProblem::assemble_hessian(const VecX& x, bool project_psd) {
  BlockAssembler& H = assembler();
  H.set_zero();
  for (const auto& e : energies_) e->add_hessian(x, H, project_psd);
  return H;
}

bool StaticsProblem::is_admissible(const VecX& x, std::string* why) const {
  if (x.size() != num_dofs()) {
    if (why != nullptr) *why = detail::concat("positions have ", x.size(), " entries, expected ", num_dofs());
    return false;
  }
  if (!x.allFinite()) {
    if (why != nullptr) *why = "positions contain NaN or infinity";
    return false;
  }
  for (const auto& e : energies_)
    if (!e->is_admissible(x, why)) return false;
  return true;
}

double StaticsProblem::reference_force() const {
  double weight = 0.0, elastic = 0.0;
  for (const auto& e : energies_) {
    if (auto g = std::dynamic_pointer_cast<GravityEnergy>(e)) weight += g->weight();
    if (auto nh = std::dynamic_pointer_cast<NeoHookeanEnergy>(e)) {
      const double h = nh->mesh().mean_edge_length();
      for (const Material& m : nh->materials()) elastic = std::max(elastic, m.youngs_modulus * h * h);
    }
  }
  if (weight > 0.0) return weight;
  if (elastic > 0.0) return elastic;
  return 1.0;
}

}  // namespace pliant
