#include "common/derivative_checks.hpp"

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/linalg/linear_solver.hpp>
#include <pliant/mesh/generators.hpp>

namespace pliant {
namespace {

// An elastic stiffness matrix held by springs at a few nodes: SPD, FEM-like.
BlockAssembler stiffness_matrix(double spring) {
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.2, 0.03, 0.03), {10, 2, 2}));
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

TEST(LinearSolver, EverySolverSolvesAnSpdSystem) {
  const BlockAssembler H = stiffness_matrix(1e3);
  const MatX A = testing::dense_symmetric(H.matrix());
  MatX b = MatX::Random(A.rows(), 3);
  for (const std::string& name : available_linear_solvers()) {
    auto solver = make_linear_solver(name);
    EXPECT_EQ(solver->name(), name);
    solver->analyze_pattern(H.matrix());
    ASSERT_TRUE(solver->factorize(H.matrix())) << name;
    const MatX x = solver->solve(b);
    EXPECT_LT((A * x - b).norm() / b.norm(), 1e-10) << name;
    EXPECT_FALSE(solver->describe().empty());
  }
}

TEST(LinearSolver, ReportsNotPositiveDefinite) {
  BlockAssembler H = stiffness_matrix(1e3);
  H.matrix().valuePtr()[H.value_index(7, 7)] = -1e6;
  for (const std::string& name : available_linear_solvers()) {
    auto solver = make_linear_solver(name);
    solver->analyze_pattern(H.matrix());
    EXPECT_FALSE(solver->factorize(H.matrix())) << name;
    EXPECT_FALSE(solver->has_factorization());
    EXPECT_THROW(solver->solve(MatX::Ones(H.matrix().rows(), 1)), std::logic_error);
  }
}

TEST(LinearSolver, UnknownNameListsTheAvailableOnes) {
  try {
    make_linear_solver("pardiso");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("eigen"), std::string::npos);
  }
}

}  // namespace
}  // namespace pliant
