#include "common/derivative_checks.hpp"
#include "linalg/held_box_stiffness.hpp"

#include <pliant/linalg/linear_solver.hpp>

namespace pliant {
namespace {

BlockAssembler stiffness_matrix(double spring) { return testing::held_box_stiffness({10, 2, 2}, spring); }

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
