// The stability margin: Lanczos modes against a dense generalized eigen-solve, and the buckling
// load of a clamped-clamped column against Euler's formula.
#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/mesh/generators.hpp>
#include <pliant/solvers/stability.hpp>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include <cmath>

namespace pliant {
namespace {

constexpr double kPi = 3.14159265358979323846;

VecX dof_masses(const GravityEnergy& g) {
  const VecX& m = g.nodal_masses();
  VecX out(3 * m.size());
  for (Index i = 0; i < m.size(); ++i) out.segment<3>(3 * i).setConstant(m[i]);
  return out;
}

TEST(LowestModes, MatchTheDenseGeneralizedEigenproblem) {
  // a small bar sagging under gravity, held at one end by springs (a cantilever)
  const auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.2, 0.03, 0.03), {6, 2, 2}));
  const Material mat;
  auto problem = std::make_shared<StaticsProblem>(mesh);
  problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, mat));
  auto gravity = std::make_shared<GravityEnergy>(*mesh, mat.density, Vec3(0, 0, -9.81));
  problem->add_energy(gravity);
  std::vector<Index> held;
  for (Index i = 0; i < mesh->num_nodes(); ++i)
    if (mesh->rest_positions()(i, 0) < -0.099) held.push_back(i);
  VecXi nodes = Eigen::Map<VecXi>(held.data(), static_cast<Index>(held.size()));
  MatX3 at(nodes.size(), 3);
  for (Index k = 0; k < nodes.size(); ++k) at.row(k) = mesh->rest_positions().row(nodes[k]);
  problem->add_energy(std::make_shared<AnchorSprings>(mesh->num_nodes(), nodes, at, 1e3));
  StaticsSolver solver(problem);
  ASSERT_TRUE(solver.solve().converged());

  ModeOptions opt;
  opt.count = 4;
  const ModeAnalysis a = lowest_modes(solver, dof_masses(*gravity), opt);
  ASSERT_TRUE(a.positive_definite);
  ASSERT_TRUE(a.converged);
  ASSERT_EQ(a.eigenvalues.size(), 4);

  // witness: the dense pencil (H, M) from the assembled Hessian at the solution
  problem->assemble_hessian(solver.positions(), false);
  const MatX H = MatX(problem->assembler().matrix()).selfadjointView<Eigen::Upper>();
  const MatX M = dof_masses(*gravity).asDiagonal();
  Eigen::GeneralizedSelfAdjointEigenSolver<MatX> dense(H, M);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(a.eigenvalues[i], dense.eigenvalues()[i], 1e-6 * dense.eigenvalues()[i]) << i;
  // modes: M-normalised and equal to the dense ones up to sign
  const MatX vtMv = a.modes.transpose() * M * a.modes;
  EXPECT_LT((vtMv - MatX::Identity(4, 4)).cwiseAbs().maxCoeff(), 1e-6);
  for (int i = 0; i < 2; ++i) {
    const VecX d = dense.eigenvectors().col(i) / std::sqrt(dense.eigenvectors().col(i).dot(M * dense.eigenvectors().col(i)));
    EXPECT_NEAR(std::abs(a.modes.col(i).dot(M * d)), 1.0, 1e-5) << i;
  }
  // the margin of a cantilever is its first bending mode: lambda = omega^2 of Euler-Bernoulli,
  // (1.875^2 / L^2)^2 EI / (rho A); a mesh two elements thick is stiffer in bending, never softer
  const double L = 0.2, side = 0.03, I = side * side * side * side / 12.0, A = side * side;
  const double beam = std::pow(1.8751 * 1.8751 / (L * L), 2) * mat.youngs_modulus * I / (mat.density * A);
  EXPECT_GT(a.eigenvalues[0], 0.9 * beam);
  EXPECT_LT(a.eigenvalues[0], 3.0 * beam);
}

TEST(LowestModes, ReportAnIndefiniteHessianInsteadOfFailing) {
  const auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.1, 0.02, 0.02), {2, 1, 1}));
  auto problem = std::make_shared<StaticsProblem>(mesh);
  problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, Material{}));
  StaticsSolver solver(problem);  // nothing holds it: rigid motions make H singular
  const ModeAnalysis a = lowest_modes(solver, VecX::Ones(3 * mesh->num_nodes()));
  EXPECT_FALSE(a.positive_definite);
  EXPECT_EQ(a.eigenvalues.size(), 0);
  EXPECT_THROW(lowest_modes(solver, VecX::Zero(3 * mesh->num_nodes())), std::invalid_argument);
  EXPECT_THROW(lowest_modes(solver, VecX::Ones(3)), std::invalid_argument);
}

// A straight column clamped at both ends and shortened by delta: stable (margin > 0) below the
// buckling load, an unstable equilibrium above it.
struct Column {
  double L = 0.5, side = 0.02;
  std::shared_ptr<const TetMesh> mesh;
  std::shared_ptr<StaticsProblem> problem;
  std::shared_ptr<GravityEnergy> masses;
  std::unique_ptr<StaticsSolver> solver;
  VecXi ends;
  Column() {
    mesh = std::make_shared<const TetMesh>(make_box(Vec3(L, side, side), {100, 5, 5}));
    problem = std::make_shared<StaticsProblem>(mesh);
    problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, Material{}));
    masses = std::make_shared<GravityEnergy>(*mesh, Material{}.density, Vec3::Zero());
    problem->add_energy(masses);
    std::vector<Index> e;
    for (Index i = 0; i < mesh->num_nodes(); ++i)
      if (std::abs(mesh->rest_positions()(i, 0)) > 0.5 * L - 1e-9) e.push_back(i);
    ends = Eigen::Map<VecXi>(e.data(), static_cast<Index>(e.size()));
    StaticsOptions o;
    o.relative_tolerance = 1e-9;
    o.projection = PsdProjection::NEVER;  // keep the straight (symmetric) equilibrium
    solver = std::make_unique<StaticsSolver>(problem, o);
  }
  // the straight equilibrium at shortening delta (m)
  StaticsSummary solve(double delta) {
    MatX3 pos(ends.size(), 3);
    for (Index k = 0; k < ends.size(); ++k) {
      pos.row(k) = mesh->rest_positions().row(ends[k]);
      pos(k, 0) *= 1.0 - delta / L;
    }
    solver->set_fixed_nodes(ends, pos);
    MatX3 start = mesh->rest_positions();
    start.col(0) *= 1.0 - delta / L;  // a uniform compression: Newton stays on the straight branch
    return solver->solve(start);
  }
  // margin at shortening delta (m), and the axial force (N); margin <= 0 when not stable
  std::pair<double, double> at(double delta) {
    const StaticsSummary s = solve(delta);
    const VecX g = problem->gradient(solver->positions());
    double force = 0.0;  // what the right end pushes back with
    for (Index k = 0; k < ends.size(); ++k)
      if (mesh->rest_positions()(ends[k], 0) > 0) force += g[3 * ends[k]];
    if (!s.converged()) return {-1.0, -force};
    const ModeAnalysis a = lowest_modes(*solver, dof_masses(*masses));
    return {a.eigenvalues[0], -force};
  }
};

TEST(StabilityMargin, VanishesAtTheEulerBucklingLoadOfAClampedColumn) {
  Column c;
  const double E = Material{}.youngs_modulus, A = c.side * c.side, I = c.side * c.side * c.side * c.side / 12.0;
  const double euler = 4.0 * kPi * kPi * E * I / (c.L * c.L);  // clamped-clamped
  const double delta_euler = euler * c.L / (E * A);
  // the margin falls linearly with the axial load as it approaches the buckling load (the
  // softest vibration mode and the buckling mode nearly coincide): extrapolate it to zero
  const auto [m0, f0] = c.at(0.5 * delta_euler);
  const auto [m1, f1] = c.at(0.8 * delta_euler);
  ASSERT_GT(m1, 0.0);
  EXPECT_LT(m1, m0);
  EXPECT_GT(f1, f0);
  const double critical = f1 + m1 * (f1 - f0) / (m0 - m1);
  // linear tetrahedra lock in bending, so the mesh buckles above Euler's load, by less as it is
  // refined (measured: 1.39, 1.19, 1.16 times Euler with 3, 4, 5 elements across)
  EXPECT_GT(critical, 0.97 * euler) << "critical " << critical << " N, Euler " << euler << " N";
  EXPECT_LT(critical, 1.20 * euler) << "critical " << critical << " N, Euler " << euler << " N";
  // and past it the straight column is no longer a stable equilibrium
  EXPECT_LE(c.at(1.2 * delta_euler * critical / euler).first, 0.0);
  EXPECT_EQ(c.solve(1.2 * delta_euler * critical / euler).status, StaticsStatus::UNSTABLE);
  // a solve that defers the factorization at its solution finds the same equilibrium, and
  // factorize_exact_hessian() is what then says it is unstable
  const VecX unstable = c.solver->positions();
  c.solver->set_defer_final_factorization(true);
  const StaticsSummary deferred = c.solve(1.2 * delta_euler * critical / euler);
  c.solver->set_defer_final_factorization(false);
  EXPECT_EQ(deferred.status, StaticsStatus::CONVERGED);
  EXPECT_EQ((c.solver->positions() - unstable).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_FALSE(c.solver->has_exact_factorization());
  // nor can its Newton factorizations, of an indefinite Hessian, stand in for the solution's
  EXPECT_FALSE(c.solver->adopt_factorization());
  EXPECT_TRUE(std::isnan(c.solver->last_adoption_contraction()));  // refused before measuring
  EXPECT_FALSE(c.solver->factorize_exact_hessian());
}

}  // namespace
}  // namespace pliant
