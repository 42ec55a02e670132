#include "common/derivative_checks.hpp"

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/mesh/generators.hpp>
#include <pliant/solvers/statics_solver.hpp>

#include <functional>
#include <limits>
#include <string>
#include <utility>

namespace pliant {
namespace {

// The default bar: 320 x 30 x 30 mm, held at both ends by springs over the last 2 cm.
struct BarScene {
  std::shared_ptr<const TetMesh> mesh;
  std::shared_ptr<StaticsProblem> problem;
  std::shared_ptr<AnchorSprings> anchors;
  MatX3 anchor_rest;

  explicit BarScene(std::array<int, 3> cells = {27, 3, 3}) {
    mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.32, 0.03, 0.03), cells));
    const Material material{};
    problem = std::make_shared<StaticsProblem>(mesh);
    problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, material));
    problem->add_energy(std::make_shared<GravityEnergy>(*mesh, material.density, Vec3(0, 0, -9.81)));
    std::vector<Index> ids;
    for (Index i = 0; i < mesh->num_nodes(); ++i)
      if (std::abs(mesh->rest_positions()(i, 0)) >= 0.14 - 1e-9) ids.push_back(i);
    VecXi nodes = Eigen::Map<VecXi>(ids.data(), static_cast<Index>(ids.size()));
    anchor_rest.resize(nodes.size(), 3);
    for (Index k = 0; k < nodes.size(); ++k) anchor_rest.row(k) = mesh->rest_positions().row(nodes[k]);
    anchors = std::make_shared<AnchorSprings>(mesh->num_nodes(), nodes, anchor_rest,
                                              10.0 * material.youngs_modulus * mesh->mean_edge_length());
    problem->add_energy(anchors);
  }
};

// the default options, with keep_factorization as given
StaticsOptions keeping(bool keep) {
  StaticsOptions o;
  o.keep_factorization = keep;
  return o;
}

TEST(StaticsSolver, BarUnderGravityConvergesWithoutNaN) {
  BarScene scene;
  StaticsSolver solver(scene.problem);
  const StaticsSummary s = solver.solve();
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_LE(s.residual, s.tolerance);
  EXPECT_LE(s.iterations, 10);
  EXPECT_TRUE(solver.positions().allFinite());
  // the residual the solver reports is the true force at the returned state
  const VecX g = scene.problem->gradient(solver.positions());
  double r = 0;
  for (Index i = 0; i < g.size() / 3; ++i) r = std::max(r, g.segment<3>(3 * i).norm());
  EXPECT_NEAR(r, s.residual, 1e-15);
  // sag: the middle goes down, by millimetres for this foam
  const auto x = as_positions(solver.positions());
  const double sag = (scene.mesh->rest_positions().col(2) - x.col(2)).maxCoeff();
  EXPECT_GT(sag, 1e-4);
  EXPECT_LT(sag, 0.05);
  EXPECT_TRUE(solver.has_exact_factorization());
}

TEST(StaticsSolver, WarmResolveAfterSmallAnchorMoveTakesFewIterations) {
  BarScene scene;
  StaticsSolver solver(scene.problem);
  ASSERT_TRUE(solver.solve().converged());
  MatX3 moved = scene.anchor_rest;
  for (Index k = 0; k < moved.rows(); ++k)
    if (moved(k, 0) > 0) moved(k, 2) += 0.002;  // lift the right end by 2 mm
  scene.anchors->set_targets(moved);
  const StaticsSummary s = solver.solve();
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_LE(s.iterations, 3);
  // the first step reused the factorization held at the previous solution (and a final chord
  // step, if any, the one before)
  EXPECT_EQ(s.factorizations, s.iterations - s.chord_steps);
  EXPECT_TRUE(solver.has_exact_factorization());
}

// A solve started away from the held factorization's state, as from a first-order prediction:
// the bar tilted about its left end so that its right end is lifted with the grip.
StaticsSummary solve_after_lifting(BarScene& scene, StaticsSolver& solver, double lift) {
  MatX3 moved = scene.anchor_rest;
  for (Index k = 0; k < moved.rows(); ++k)
    if (moved(k, 0) > 0) moved(k, 2) += lift;
  scene.anchors->set_targets(moved);
  MatX3 start = as_positions(solver.positions());
  const MatX3& rest = scene.mesh->rest_positions();
  start.col(2).array() += lift * (rest.col(0).array() + 0.16) / 0.32;
  return solver.solve(start);
}

// Two default bars solved, then both lifted by `lift`: one solved with `options`, one by plain
// Newton (a factorization every step). Both must converge to the same equilibrium, within the
// tolerance, and the first must then hold the exact factorization there. Returns (with options, Newton).
StaticsOptions plain_newton() {
  StaticsOptions o;
  o.final_chord_step = false;
  o.krylov_iterations = 0;
  return o;
}

std::pair<StaticsSummary, StaticsSummary> lifted_against_newton(const StaticsOptions& options, double lift) {
  BarScene scene, newton_scene;
  StaticsSolver solver(scene.problem, options), newton(newton_scene.problem, plain_newton());
  EXPECT_TRUE(solver.solve().converged());
  EXPECT_TRUE(newton.solve().converged());
  const StaticsSummary s = solve_after_lifting(scene, solver, lift);
  const StaticsSummary n = solve_after_lifting(newton_scene, newton, lift);
  EXPECT_TRUE(s.converged()) << s.brief_report();
  EXPECT_TRUE(n.converged()) << n.brief_report();
  EXPECT_LT((solver.positions() - newton.positions()).cwiseAbs().maxCoeff(), 1e-7);
  EXPECT_TRUE(solver.has_exact_factorization());
  const MatX rhs = MatX::Random(scene.problem->num_dofs(), 1);
  const MatX H = testing::dense_symmetric(scene.problem->assemble_hessian(solver.positions(), false).matrix());
  EXPECT_LT((H * solver.solve_with_hessian(rhs) - rhs).norm() / rhs.norm(), 1e-9);
  return {s, n};
}

TEST(StaticsSolver, ChordStepsReuseAnEarlierFactorizationWhileTheyContract) {
  StaticsOptions chord;
  chord.chord_steps = 10;
  chord.final_chord_step = false;  // counted as chord steps too: these are the first steps' only
  for (const double lift : {0.0005, 0.03}) {
    SCOPED_TRACE(lift);
    const auto [c, n] = lifted_against_newton(chord, lift);
    EXPECT_EQ(n.chord_steps, 0);
    EXPECT_GE(c.chord_steps, 1);
    if (lift < 0.001) {
      // a short move: chord steps all the way, one factorization (at the solution, for stability)
      EXPECT_EQ(c.factorizations, 1);
      EXPECT_LT(c.factorizations, n.factorizations);
    } else {
      // a long one: the earlier Hessian stops contracting and Newton takes over
      EXPECT_LT(c.chord_steps, c.iterations);
    }
  }
}

TEST(StaticsSolver, PreconditionedStepsReachNewtonsEquilibriumWithOneFactorization) {
  StaticsOptions krylov;
  krylov.krylov_iterations = 30;
  krylov.krylov_min_cost = 0.0;  // this bar's factorization is cheap: taken only when asked
  // 3 cm lifts one end far enough that the earlier Hessian alone (chord steps) stops contracting
  for (const double lift : {0.0005, 0.005, 0.03}) {
    SCOPED_TRACE(lift);
    const auto [k, n] = lifted_against_newton(krylov, lift);
    EXPECT_EQ(n.krylov_steps, 0);
    EXPECT_GE(k.krylov_steps, 1);
    EXPECT_GE(k.krylov_iterations, k.krylov_steps);
    if (k.krylov_steps == k.iterations) {
      EXPECT_EQ(k.factorizations, 1);  // only at the solution, for its stability
      EXPECT_LT(k.factorizations, n.factorizations);
    }
  }
}

TEST(StaticsSolver, PreconditionedStepsAreTakenWhereAFactorizationCostsEnough) {
  for (const std::string& name : available_linear_solvers()) {
    SCOPED_TRACE(name);
    StaticsOptions o;
    o.linear_solver = name;
    // what a factorization costs, in back-substitutions, grows with the mesh
    BarScene coarse({10, 2, 2}), bar;
    StaticsSolver small(coarse.problem, o), solver(bar.problem, o);
    EXPECT_EQ(solver.linear_solver().factorization_cost(), 0.0);  // not known before the analysis
    ASSERT_TRUE(small.solve().converged());
    ASSERT_TRUE(solver.solve().converged());
    const double cost = solver.linear_solver().factorization_cost();
    EXPECT_GT(small.linear_solver().factorization_cost(), 1.0);
    EXPECT_GT(cost, small.linear_solver().factorization_cost());
    // the default bar's is below the default threshold: Newton factorizes every step
    EXPECT_LT(cost, StaticsOptions{}.krylov_min_cost);
    StaticsSummary s = solve_after_lifting(bar, solver, 0.005);
    ASSERT_TRUE(s.converged()) << s.brief_report();
    EXPECT_EQ(s.krylov_steps, 0);
    EXPECT_EQ(s.factorizations, s.iterations + 1 - s.chord_steps);  // the final chord step's none
    // with the threshold at its cost, the same move by preconditioned steps
    for (const double threshold : {cost, 1.001 * cost}) {
      BarScene again;
      o.krylov_min_cost = threshold;
      StaticsSolver other(again.problem, o);
      ASSERT_TRUE(other.solve().converged());
      s = solve_after_lifting(again, other, 0.005);
      ASSERT_TRUE(s.converged()) << s.brief_report();
      if (threshold <= cost) {
        EXPECT_GE(s.krylov_steps, 1);
        EXPECT_LT((other.positions() - solver.positions()).cwiseAbs().maxCoeff(), 1e-7);
      } else {
        EXPECT_EQ(s.krylov_steps, 0);
      }
    }
  }
}

TEST(StaticsSolver, FinalChordStepSavesAFactorizationAndReachesNewtonsEquilibrium) {
  // lifts that take Newton two to four steps from the tilted start; the same iterates as Newton's
  // up to the first where its force fell fast enough, f^2 <= 0.5 tol f' (the same to the bar's
  // first equilibria, which either solver found within the tolerance)
  const auto same = [](double a, double b, double tol) { return std::abs(a - b) <= 1e-6 * std::abs(b) + tol; };
  int taken = 0, saved = 0;
  for (const double lift : {0.002, 0.005, 0.02}) {
    SCOPED_TRACE(lift);
    const auto [c, n] = lifted_against_newton(StaticsOptions{}, lift);
    EXPECT_EQ(n.chord_steps, 0);
    EXPECT_EQ(n.factorizations, n.iterations + 1);
    ASSERT_GE(n.iterations, 2);
    const auto& r = n.residual_history;
    size_t k = 1;
    while (k < r.size() && !(r[k] > n.tolerance && r[k] * r[k] <= 0.5 * n.tolerance * r[k - 1])) ++k;
    // (lifted_against_newton checks the equilibrium, and the exact factorization held there)
    EXPECT_LE(c.factorizations, n.factorizations);
    EXPECT_EQ(c.factorizations, c.iterations + 1 - c.chord_steps);
    if (k == r.size()) {  // never fast enough: Newton all the way
      EXPECT_EQ(c.chord_steps, 0);
      ASSERT_EQ(c.residual_history.size(), r.size());
      for (size_t i = 0; i < r.size(); ++i) EXPECT_TRUE(same(c.residual_history[i], r[i], n.tolerance)) << i;
      continue;
    }
    ++taken;
    EXPECT_EQ(c.chord_steps, 1);
    ASSERT_GT(c.residual_history.size(), k + 1);
    for (size_t i = 0; i <= k; ++i) EXPECT_TRUE(same(c.residual_history[i], r[i], n.tolerance)) << i;
    if (k + 2 == r.size() && c.residual_history.size() == k + 2) {
      ++saved;
      EXPECT_EQ(c.factorizations, n.factorizations - 1);  // converged by it: one factorization fewer
      EXPECT_LE(c.residual, c.tolerance);
    }
  }
  // 0.005: 1.1e7, 1.1e4, 1.44 tolerances, then the chord step, which converges
  EXPECT_GE(taken, 1);
  EXPECT_GE(saved, 1);
}

TEST(StaticsSolver, StiffnessChangeForcesARefactorization) {
  BarScene scene({10, 2, 2});
  StaticsSolver solver(scene.problem);
  ASSERT_TRUE(solver.solve().converged());
  scene.anchors->set_stiffness(2.0 * scene.anchors->stiffness());
  const StaticsSummary s = solver.solve();
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_EQ(s.factorizations, s.iterations + 1 - s.chord_steps);  // none at the start, nor for a final chord step
  // same answer as a solver that never reused anything
  StaticsOptions fresh;
  fresh.reuse_factorization = false;
  StaticsSolver other(scene.problem, fresh);
  ASSERT_TRUE(other.solve().converged());
  EXPECT_LT((other.positions() - solver.positions()).cwiseAbs().maxCoeff(), 1e-8);  // both within tolerance
}

TEST(StaticsSolver, TotalFactorizationsCountEverySolveAndExplicitFactorization) {
  BarScene scene({10, 2, 2});
  StaticsSolver solver(scene.problem);
  EXPECT_EQ(solver.total_factorizations(), 0);
  long expected = solver.solve().factorizations;
  ASSERT_GT(expected, 1);
  MatX3 lifted = scene.anchor_rest;
  lifted.col(2).array() += 0.002;
  scene.anchors->set_targets(lifted);
  expected += solver.solve().factorizations;
  EXPECT_EQ(solver.total_factorizations(), expected);
  EXPECT_TRUE(solver.factorize_exact_hessian());  // held already: no new one
  EXPECT_EQ(solver.total_factorizations(), expected);
  scene.anchors->set_stiffness(2.0 * scene.anchors->stiffness());  // the held one is stale
  EXPECT_TRUE(solver.factorize_exact_hessian());
  EXPECT_EQ(solver.total_factorizations(), expected + 1);
}

TEST(StaticsSolver, FactorizationAtSolutionIsTheExactHessian) {
  BarScene scene({10, 2, 2});
  StaticsSolver solver(scene.problem);
  ASSERT_TRUE(solver.solve().converged());
  ASSERT_TRUE(solver.has_exact_factorization());
  const MatX rhs = MatX::Random(scene.problem->num_dofs(), 2);
  const MatX y = solver.solve_with_hessian(rhs);
  // compare with the freshly assembled Hessian at the returned positions
  StaticsProblem& p = *scene.problem;
  const MatX H = testing::dense_symmetric(p.assemble_hessian(solver.positions(), false).matrix());
  EXPECT_LT((H * y - rhs).norm() / rhs.norm(), 1e-9);
}

TEST(StaticsSolver, DeferredFinalFactorizationLeavesItToWhoNeedsIt) {
  // the same iterates, one factorization fewer, and the exact one made on demand
  BarScene plain_scene({10, 2, 2}), deferring_scene({10, 2, 2});
  StaticsSolver plain(plain_scene.problem), deferring(deferring_scene.problem);
  deferring.set_defer_final_factorization(true);
  MatX3 lifted = plain_scene.anchor_rest;
  lifted.col(2).array() += 0.01;
  for (BarScene* scene : {&plain_scene, &deferring_scene}) scene->anchors->set_targets(lifted);
  const StaticsSummary p = plain.solve(), d = deferring.solve();
  ASSERT_TRUE(p.converged()) << p.brief_report();
  ASSERT_TRUE(d.converged()) << d.brief_report();
  EXPECT_EQ(d.iterations, p.iterations);
  EXPECT_EQ(d.factorizations, p.factorizations - 1);
  EXPECT_EQ((deferring.positions() - plain.positions()).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_TRUE(plain.has_exact_factorization());
  EXPECT_FALSE(deferring.has_exact_factorization());
  EXPECT_THROW(deferring.solve_with_hessian(MatX::Ones(deferring_scene.problem->num_dofs(), 1)), std::logic_error);
  const long before = deferring.total_factorizations();
  ASSERT_TRUE(deferring.factorize_exact_hessian());
  EXPECT_EQ(deferring.total_factorizations(), before + 1);
  const MatX rhs = MatX::Random(plain_scene.problem->num_dofs(), 2);
  EXPECT_EQ((deferring.solve_with_hessian(rhs) - plain.solve_with_hessian(rhs)).cwiseAbs().maxCoeff(), 0.0);
}

TEST(StaticsSolver, DeferredSolveThatStartsConvergedFactorizesNothing) {
  // an optimizer's trial whose first-order start already balances the forces: if the trial is
  // rejected, it must have cost no factorization
  BarScene scene({10, 2, 2}), other_scene({10, 2, 2});
  StaticsSolver solver(scene.problem), other(other_scene.problem);
  ASSERT_TRUE(solver.solve().converged());
  MatX3 lifted = scene.anchor_rest;
  lifted.col(2).array() += 0.01;
  other_scene.anchors->set_targets(lifted);
  ASSERT_TRUE(other.solve().converged());
  // the lifted equilibrium, solved elsewhere, as the start
  scene.anchors->set_targets(lifted);
  solver.set_defer_final_factorization(true);
  const long before = solver.total_factorizations();
  const StaticsSummary s = solver.solve(as_positions(other.positions()));
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_EQ(s.iterations, 0);
  EXPECT_EQ(s.factorizations, 0);
  EXPECT_EQ(solver.total_factorizations(), before);
  EXPECT_FALSE(solver.has_exact_factorization());
  ASSERT_TRUE(solver.factorize_exact_hessian());  // made when the trial is accepted
  EXPECT_EQ(solver.total_factorizations(), before + 1);
  const MatX rhs = MatX::Random(scene.problem->num_dofs(), 1);
  EXPECT_LT((solver.solve_with_hessian(rhs) - other.solve_with_hessian(rhs)).cwiseAbs().maxCoeff(),
            1e-12 * other.solve_with_hessian(rhs).cwiseAbs().maxCoeff());
}

// An optimizer's accepted trial: a deferred solve from a start near the equilibrium (a
// prediction) converges with the factorization made at its start; adopting it costs one
// back-substitution and stands in for the solution's within the contraction it measured.
struct NearStartTrial {
  BarScene scene{{10, 2, 2}}, exact_scene{{10, 2, 2}};
  StaticsSolver solver{scene.problem}, exact{exact_scene.problem};
  StaticsSummary trial;
  explicit NearStartTrial(double offset = 5e-6, const StaticsOptions& options = {}) {
    solver.set_options(options);
    MatX3 lifted = scene.anchor_rest;
    lifted.col(2).array() += 0.01;
    for (BarScene* s : {&scene, &exact_scene}) s->anchors->set_targets(lifted);
    EXPECT_TRUE(exact.solve().converged());
    VecX start = exact.positions();
    for (Index i = 0; i < start.size(); ++i) start[i] += offset * std::sin(0.7 * static_cast<double>(i));
    solver.set_defer_final_factorization(true);
    trial = solver.solve(as_positions(start));
    solver.set_defer_final_factorization(false);
  }
};

TEST(StaticsSolver, AdoptedFactorizationStandsInForTheSolutionsAfterAContractingStep) {
  NearStartTrial t;
  ASSERT_TRUE(t.trial.converged()) << t.trial.brief_report();
  ASSERT_EQ(t.trial.factorizations, 1);
  EXPECT_FALSE(t.solver.has_exact_factorization());
  const long before = t.solver.total_factorizations();
  ASSERT_TRUE(t.solver.adopt_factorization());
  EXPECT_EQ(t.solver.total_factorizations(), before);
  const double theta = t.solver.last_adoption_contraction();
  EXPECT_GT(theta, 0.0);
  EXPECT_LE(theta, StaticsOptions{}.adopt_contraction);
  EXPECT_TRUE(t.solver.factorization_adopted());
  // it counts as exact only while the solver accepts adopted factorizations (an optimizer's run)
  EXPECT_FALSE(t.solver.has_exact_factorization());
  t.solver.set_accept_adopted(true);
  EXPECT_TRUE(t.solver.has_exact_factorization());
  EXPECT_TRUE(t.solver.factorize_exact_hessian());
  EXPECT_EQ(t.solver.total_factorizations(), before);
  // its solves are those of the Hessian a step away: close to the exact ones, not equal
  const MatX rhs = MatX::Random(t.scene.problem->num_dofs(), 3);
  const MatX adopted = t.solver.solve_with_hessian(rhs), exact = t.exact.solve_with_hessian(rhs);
  const double error = (adopted - exact).norm() / exact.norm();
  EXPECT_GT(error, 0.0);
  EXPECT_LT(error, 1e-3);
  // nothing more to adopt; outside the run the exact factorization is made on demand
  EXPECT_FALSE(t.solver.adopt_factorization());
  EXPECT_TRUE(std::isnan(t.solver.last_adoption_contraction()));
  t.solver.set_accept_adopted(false);
  ASSERT_TRUE(t.solver.factorize_exact_hessian());
  EXPECT_EQ(t.solver.total_factorizations(), before + 1);
  EXPECT_FALSE(t.solver.factorization_adopted());
  // the two solves end within the force tolerance of each other: their exact Hessians differ by that
  const double exact_error = (t.solver.solve_with_hessian(rhs) - exact).norm() / exact.norm();
  EXPECT_LT(exact_error, 0.01 * error) << exact_error << " " << error;
}

TEST(StaticsSolver, AdoptionIsRefusedWhereItCannotStandIn) {
  {  // the step did not contract enough for the threshold
    StaticsOptions strict;
    strict.adopt_contraction = 1e-14;
    NearStartTrial t(5e-6, strict);
    ASSERT_TRUE(t.trial.converged());
    EXPECT_FALSE(t.solver.adopt_factorization());
    EXPECT_GT(t.solver.last_adoption_contraction(), strict.adopt_contraction);  // measured, then refused
    EXPECT_FALSE(t.solver.factorization_adopted());
  }
  {  // switched off
    StaticsOptions off;
    off.adopt_contraction = 0.0;
    NearStartTrial t(5e-6, off);
    ASSERT_TRUE(t.trial.converged());
    EXPECT_FALSE(t.solver.adopt_factorization());
  }
  {  // moved since: the factorization is no longer the last step's
    NearStartTrial t;
    ASSERT_TRUE(t.trial.converged());
    t.solver.set_positions(as_positions(t.exact.positions()));
    EXPECT_FALSE(t.solver.adopt_factorization());
  }
  {  // a solve that factorized at its solution has nothing to adopt
    NearStartTrial t;
    ASSERT_TRUE(t.trial.converged());
    ASSERT_TRUE(t.solver.factorize_exact_hessian());
    EXPECT_FALSE(t.solver.adopt_factorization());
    EXPECT_FALSE(t.solver.factorization_adopted());
  }
  {  // other fixed nodes: the held matrix has other identity rows
    NearStartTrial t;
    ASSERT_TRUE(t.trial.converged());
    const VecXi node = (VecXi(1) << 3).finished();
    t.solver.set_fixed_nodes(node, as_positions(t.solver.positions()).row(3));
    EXPECT_FALSE(t.solver.adopt_factorization());
  }
  {  // another linear solver: the factor is gone
    NearStartTrial t;
    ASSERT_TRUE(t.trial.converged());
    StaticsOptions eigen = t.solver.options();
    eigen.linear_solver = "eigen";
    t.solver.set_options(eigen);
    EXPECT_FALSE(t.solver.adopt_factorization());
  }
  {  // a stiffer grip: the Hessian factorized is no longer this problem's
    NearStartTrial t;
    ASSERT_TRUE(t.trial.converged());
    t.scene.anchors->set_stiffness(2.0 * t.scene.anchors->stiffness());
    EXPECT_FALSE(t.solver.adopt_factorization());
  }
}

TEST(StaticsSolver, AdoptionAfterAFinalChordStepMeasuresFromWhereTheFactorizationWasMade) {
  // a Newton step and a final chord step with its factorization: the iterate it was made at is
  // two steps back, and the contraction is measured against both steps together
  for (double offset : {5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4}) {
    NearStartTrial t(offset);
    ASSERT_TRUE(t.trial.converged()) << t.trial.brief_report();
    if (t.trial.factorizations != 1 || t.trial.chord_steps != 1) continue;
    ASSERT_EQ(t.trial.iterations, 2);
    ASSERT_TRUE(t.solver.adopt_factorization()) << t.solver.last_adoption_contraction();
    t.solver.set_accept_adopted(true);
    const MatX rhs = MatX::Random(t.scene.problem->num_dofs(), 2);
    const MatX exact = t.exact.solve_with_hessian(rhs);
    EXPECT_LT((t.solver.solve_with_hessian(rhs) - exact).norm(), 1e-3 * exact.norm());
    return;
  }
  FAIL() << "no start offset gave one Newton step and one final chord step";
}

TEST(StaticsSolver, AnAdoptedFactorizationCertifiesNoSolveOutsideARun) {
  // back at the adopted state with adoption no longer accepted, a solve that starts converged
  // makes the exact factorization before it says CONVERGED (a stable equilibrium)
  NearStartTrial t;
  ASSERT_TRUE(t.trial.converged());
  ASSERT_TRUE(t.solver.adopt_factorization());
  const StaticsSummary s = t.solver.solve();
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_EQ(s.iterations, 0);
  EXPECT_EQ(s.factorizations, 1);
  EXPECT_FALSE(t.solver.factorization_adopted());
  EXPECT_TRUE(t.solver.has_exact_factorization());
  // while accepted, the same solve costs nothing
  NearStartTrial u;
  ASSERT_TRUE(u.solver.adopt_factorization());
  u.solver.set_accept_adopted(true);
  const StaticsSummary r = u.solver.solve();
  ASSERT_TRUE(r.converged());
  EXPECT_EQ(r.factorizations, 0);
  EXPECT_TRUE(u.solver.factorization_adopted());
}

TEST(StaticsSolver, AnAdoptedFactorizationIsKeptWithWhatItIs) {
  // a rejected trial returns to an adopted state: its factorization comes back, still adopted
  NearStartTrial t;
  ASSERT_TRUE(t.trial.converged());
  ASSERT_TRUE(t.solver.adopt_factorization());
  const VecX adopted_at = t.solver.positions();
  const long before = t.solver.total_factorizations();
  MatX3 other = as_positions(adopted_at);
  other.col(2).array() += 1e-4;
  t.solver.set_positions(other);
  ASSERT_TRUE(t.solver.solve().converged());
  t.solver.set_positions(as_positions(adopted_at));
  EXPECT_TRUE(t.solver.factorization_adopted());
  EXPECT_FALSE(t.solver.has_exact_factorization());
  t.solver.set_accept_adopted(true);
  EXPECT_TRUE(t.solver.has_exact_factorization());
  EXPECT_GT(t.solver.total_factorizations(), before);  // the other solve's
}

TEST(StaticsSolver, KeptFactorizationIsTakenBackOnReturningToItsState) {
  // an optimizer's rejected trial: solve elsewhere, then go back to the earlier equilibrium,
  // with each linear solver (CHOLMOD copies its factor, Eigen analyses again)
  for (const std::string name : available_linear_solvers()) {
    SCOPED_TRACE(name);
    StaticsOptions options;
    options.linear_solver = name;
    BarScene scene({10, 2, 2});
    StaticsSolver solver(scene.problem, options);
    ASSERT_TRUE(solver.solve().converged());
    const VecX x0 = solver.positions();
    const MatX rhs = MatX::Random(scene.problem->num_dofs(), 2);
    const MatX y0 = solver.solve_with_hessian(rhs);
    MatX3 lifted = scene.anchor_rest;
    lifted.col(2).array() += 0.01;
    scene.anchors->set_targets(lifted);
    const StaticsSummary trial = solver.solve();
    ASSERT_TRUE(trial.converged()) << trial.brief_report();
    ASSERT_GT(trial.factorizations, 0);
    scene.anchors->set_targets(scene.anchor_rest);
    const long before = solver.total_factorizations();
    solver.set_positions(as_positions(x0));
    ASSERT_TRUE(solver.has_exact_factorization());
    EXPECT_EQ((solver.solve_with_hessian(rhs) - y0).cwiseAbs().maxCoeff(), 0.0);  // the same factor
    const StaticsSummary back = solver.solve();  // already balanced: no factorization
    EXPECT_TRUE(back.converged()) << back.brief_report();
    EXPECT_EQ(back.factorizations, 0);
    EXPECT_EQ(solver.total_factorizations(), before);
    // the two latest states' are kept, a new one replacing the older
    scene.anchors->set_targets(lifted);
    ASSERT_TRUE(solver.solve().converged());
    const VecX x1 = solver.positions();
    lifted.col(2).array() += 0.01;
    scene.anchors->set_targets(lifted);
    ASSERT_TRUE(solver.solve().converged());
    const VecX x2 = solver.positions();
    const long kept = solver.total_factorizations();
    for (const VecX* x : {&x1, &x2, &x1}) {
      solver.set_positions(as_positions(*x));
      EXPECT_TRUE(solver.has_exact_factorization());
    }
    solver.set_positions(as_positions(x0));
    EXPECT_FALSE(solver.has_exact_factorization());
    EXPECT_EQ(solver.total_factorizations(), kept);
    // a Hessian-affecting change makes the kept factorization stale
    scene.anchors->set_stiffness(2.0 * scene.anchors->stiffness());
    solver.set_positions(as_positions(x0));
    solver.set_positions(as_positions(x1));
    EXPECT_FALSE(solver.has_exact_factorization());
  }
  // switched off, a return costs a factorization as before
  BarScene scene({10, 2, 2});
  StaticsSolver solver(scene.problem, keeping(false));
  ASSERT_TRUE(solver.solve().converged());
  const VecX x0 = solver.positions();
  MatX3 lifted = scene.anchor_rest;
  lifted.col(2).array() += 0.01;
  scene.anchors->set_targets(lifted);
  ASSERT_TRUE(solver.solve().converged());
  solver.set_positions(as_positions(x0));
  EXPECT_FALSE(solver.has_exact_factorization());
}

TEST(StaticsSolver, InvertedStartIsAStatusAndLosesNothing) {
  // nothing: the positions, nor the exact factorization held there, kept in two factors or not
  // (a trial's inverted prediction is refused this way, and the solve goes on from the state)
  for (bool keep : {true, false}) {
    BarScene scene({10, 2, 2});
    StaticsSolver solver(scene.problem, keeping(keep));
    ASSERT_TRUE(solver.solve().converged());
    const VecX solved = solver.positions();
    ASSERT_TRUE(solver.has_exact_factorization());
    MatX3 bad = as_positions(solved);
    bad.row(scene.mesh->tets()(5, 0)) += Eigen::RowVector3d(0.05, 0.05, 0.05);
    const StaticsSummary s = solver.solve(bad);
    EXPECT_EQ(s.status, StaticsStatus::INVALID_START);
    EXPECT_NE(s.message.find("inverted"), std::string::npos) << s.message;
    EXPECT_EQ(solver.positions(), solved);
    EXPECT_TRUE(solver.has_exact_factorization()) << "keep_factorization " << keep;
    MatX3 nan = as_positions(solved);
    nan(3, 1) = std::nan("");
    EXPECT_EQ(solver.solve(nan).status, StaticsStatus::INVALID_START);
    EXPECT_TRUE(solver.has_exact_factorization());
    EXPECT_THROW(solver.set_positions(bad), std::invalid_argument);
    // and the solve from there starts with the factorization it held
    const StaticsSummary again = solver.solve();
    EXPECT_TRUE(again.converged());
    EXPECT_EQ(again.factorizations, 0) << "keep_factorization " << keep;
  }
}

TEST(StaticsSolver, UnheldObjectFailsAsAStatusWithFinitePositions) {
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.1, 0.02, 0.02), {5, 1, 1}));
  auto problem = std::make_shared<StaticsProblem>(mesh);
  problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, Material{}));
  problem->add_energy(std::make_shared<GravityEnergy>(*mesh, 40.0, Vec3(0, 0, -9.81)));
  StaticsOptions opt;
  opt.max_iterations = 8;
  StaticsSolver solver(problem, opt);
  const StaticsSummary s = solver.solve();  // free fall has no equilibrium
  EXPECT_FALSE(s.converged());
  EXPECT_TRUE(solver.positions().allFinite());
  EXPECT_FALSE(s.message.empty());
}

TEST(StaticsSolver, MaxIterationsIsReported) {
  BarScene scene({10, 2, 2});
  StaticsOptions opt;
  opt.max_iterations = 1;
  StaticsSolver solver(scene.problem, opt);
  const StaticsSummary s = solver.solve();
  EXPECT_EQ(s.status, StaticsStatus::MAX_ITERATIONS);
  EXPECT_EQ(s.iterations, 1);
  EXPECT_EQ(s.residual_history.size(), 2u);
}

TEST(StaticsSolver, StagnationEndsTheSolveEarly) {
  // a tolerance below round-off: the residual stalls at machine precision
  BarScene scene({10, 2, 2});
  StaticsOptions opt;
  opt.relative_tolerance = 1e-15;
  StaticsSolver solver(scene.problem, opt);
  const StaticsSummary s = solver.solve();
  EXPECT_EQ(s.status, StaticsStatus::STAGNATED) << s.brief_report();
  EXPECT_LT(s.iterations, opt.max_iterations);
  EXPECT_LT(s.residual, 1e-9 * scene.problem->reference_force());
  EXPECT_NE(s.message.find("stopped decreasing"), std::string::npos);
  opt.stagnation_window = 0;  // disabled: runs to max_iterations
  StaticsSolver patient(scene.problem, opt);
  EXPECT_EQ(patient.solve().status, StaticsStatus::MAX_ITERATIONS);
}

TEST(StaticsSolver, StagnationWindowLeavesConvergingSolvesAlone) {
  BarScene scene;
  StaticsOptions off;
  off.stagnation_window = 0;
  StaticsSolver with(scene.problem), without(scene.problem, off);
  const StaticsSummary a = with.solve(), b = without.solve();
  ASSERT_TRUE(a.converged()) << a.brief_report();
  EXPECT_EQ(a.iterations, b.iterations);
}

TEST(StaticsSolver, InterruptEndsTheSolveAsAStatus) {
  BarScene scene;
  StaticsSolver solver(scene.problem);
  int calls = 0;
  solver.set_interrupt([&] { return ++calls > 2; });
  const VecX start = solver.positions();
  const StaticsSummary s = solver.solve();
  EXPECT_EQ(s.status, StaticsStatus::INTERRUPTED) << s.brief_report();
  EXPECT_EQ(s.iterations, 2);
  EXPECT_TRUE(solver.positions().allFinite());
  solver.set_interrupt(nullptr);  // cleared: the next solve runs to convergence from where it stopped
  EXPECT_TRUE(solver.solve().converged());
  EXPECT_GT((solver.positions() - start).norm(), 0.0);
  solver.set_interrupt([] { return true; });  // a state already solved is reported as such
  const StaticsSummary again = solver.solve();
  EXPECT_EQ(again.status, StaticsStatus::CONVERGED) << again.brief_report();
  EXPECT_EQ(again.iterations, 0);
}

TEST(StaticsSolver, OptionsAreValidated) {
  BarScene scene({4, 1, 1});
  StaticsOptions opt;
  opt.relative_tolerance = -1;
  EXPECT_THROW(StaticsSolver(scene.problem, opt), std::invalid_argument);
  opt = StaticsOptions{};
  opt.linear_solver = "nope";
  EXPECT_THROW(StaticsSolver(scene.problem, opt), std::invalid_argument);
  opt = StaticsOptions{};
  opt.stagnation_window = -1;
  EXPECT_THROW(StaticsSolver(scene.problem, opt), std::invalid_argument);
  // chord and preconditioned steps: counts >= 0, the contraction and tolerance in (0, 1)
  const std::function<void(StaticsOptions&)> bad[] = {
      [](StaticsOptions& o) { o.chord_steps = -1; },
      [](StaticsOptions& o) { o.chord_steps = 3, o.chord_contraction = 1.0; },
      [](StaticsOptions& o) { o.krylov_iterations = -1; },
      [](StaticsOptions& o) { o.krylov_iterations = 10, o.krylov_tolerance = 0.0; },
      [](StaticsOptions& o) { o.krylov_min_cost = -1.0; },
      [](StaticsOptions& o) { o.krylov_min_cost = std::numeric_limits<double>::quiet_NaN(); },
      [](StaticsOptions& o) { o.prediction_order = 0; },
      [](StaticsOptions& o) { o.prediction_order = 3; },
      [](StaticsOptions& o) { o.adopt_contraction = -0.1; },
      [](StaticsOptions& o) { o.adopt_contraction = 1.0; },
      [](StaticsOptions& o) { o.adopt_contraction = std::numeric_limits<double>::quiet_NaN(); },
  };
  for (const auto& make_bad : bad) {
    opt = StaticsOptions{};
    make_bad(opt);
    EXPECT_FALSE(opt.is_valid(nullptr));
  }
}

TEST(StaticsSolver, AllLinearSolversAndProjectionModesAgree) {
  BarScene scene({10, 2, 2});
  VecX reference;
  for (const std::string& name : available_linear_solvers())
    for (PsdProjection mode : {PsdProjection::NEVER, PsdProjection::ALWAYS, PsdProjection::AUTO}) {
      StaticsOptions opt;
      opt.linear_solver = name;
      opt.projection = mode;
      opt.relative_tolerance = 1e-9;
      StaticsSolver solver(scene.problem, opt);
      const StaticsSummary s = solver.solve();
      ASSERT_TRUE(s.converged()) << name << ": " << s.brief_report();
      if (reference.size() == 0) reference = solver.positions();
      EXPECT_LT((solver.positions() - reference).cwiseAbs().maxCoeff(), 1e-9) << name;
    }
}

TEST(StaticsSolver, LargeAnchorMoveNeedsProjectionAndStillConverges) {
  // twisting one end by 90 degrees at once: far from equilibrium, the exact Hessian is indefinite
  BarScene scene({16, 2, 2});
  StaticsSolver solver(scene.problem);
  ASSERT_TRUE(solver.solve().converged());
  MatX3 twisted = scene.anchor_rest;
  for (Index k = 0; k < twisted.rows(); ++k)
    if (twisted(k, 0) > 0) {
      const double y = twisted(k, 1), z = twisted(k, 2);
      twisted(k, 1) = -z;
      twisted(k, 2) = y;
      twisted(k, 0) -= 0.06;  // and push the ends 6 cm together
    }
  scene.anchors->set_targets(twisted);
  const StaticsSummary s = solver.solve();
  EXPECT_TRUE(s.converged()) << s.brief_report();
  EXPECT_TRUE(solver.positions().allFinite());
  std::string why;
  EXPECT_TRUE(scene.problem->is_admissible(solver.positions(), &why)) << why;
}

TEST(StaticsSolver, FixedNodesStayPut) {
  BarScene scene({10, 2, 2});
  StaticsSolver solver(scene.problem);
  VecXi fixed(2);
  fixed << 0, 1;
  MatX3 at(2, 3);
  at.row(0) = scene.mesh->rest_positions().row(0) + Eigen::RowVector3d(0, 0, 0.001);
  at.row(1) = scene.mesh->rest_positions().row(1) + Eigen::RowVector3d(0, 0, 0.001);
  solver.set_fixed_nodes(fixed, at);
  const StaticsSummary s = solver.solve();
  ASSERT_TRUE(s.converged()) << s.brief_report();
  const auto x = as_positions(solver.positions());
  EXPECT_EQ(Eigen::RowVector3d(x.row(0)), Eigen::RowVector3d(at.row(0)));
  EXPECT_EQ(Eigen::RowVector3d(x.row(1)), Eigen::RowVector3d(at.row(1)));
  EXPECT_THROW(solver.set_fixed_nodes(fixed, at.topRows(1)), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
