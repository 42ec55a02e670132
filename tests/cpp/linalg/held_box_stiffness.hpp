#pragma once
// The linear-solver tests' matrix: an elastic stiffness matrix held by springs at a few nodes,
// SPD and FEM-like.

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/linalg/block_assembler.hpp>
#include <pliant/mesh/generators.hpp>

#include <array>
#include <memory>

namespace pliant::testing {

/// The Hessian at rest of a 200 x 30 x 30 mm box of `cells`, its first 4 nodes held by springs
/// of stiffness `spring` (N/m).
inline BlockAssembler held_box_stiffness(std::array<int, 3> cells, double spring) {
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.2, 0.03, 0.03), cells));
  NeoHookeanEnergy elastic(mesh, Material{});
  VecXi nodes(4);
  nodes << 0, 1, 2, 3;
  AnchorSprings springs(mesh->num_nodes(), nodes, mesh->rest_positions().topRows(4), spring);
  BlockAssembler H(mesh->num_nodes());
  elastic.declare_pattern(H);
  springs.declare_pattern(H);
  H.finalize();
  elastic.bind(H);
  springs.bind(H);
  H.set_zero();
  const VecX x = flatten(mesh->rest_positions());
  elastic.add_hessian(x, H, false);
  springs.add_hessian(x, H, false);
  return H;
}

}  // namespace pliant::testing
