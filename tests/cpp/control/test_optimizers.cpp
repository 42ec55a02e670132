// Each optimizer on the two-arm bar: node targets taken from the equilibrium at a known theta
// are reached, within the limits, with the scene left at the result; and the iteration counts
// stay where they are (an optimizer that silently needs twice the iterations fails here).
#include "control/two_arm_bar.hpp"

#include <pliant/control/ipopt_optimizer.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>
#include <pliant/control/stability_barrier.hpp>

#include <cmath>
#include <limits>

namespace pliant {
namespace {

using testing::bar_scene;

const VecX kTrue = (VecX(4) << 0.12, -0.15, -0.08, 0.2).finished();

struct ReachableTargets {
  std::shared_ptr<ShapeScene> scene = bar_scene();
  Objective objective;
  ReachableTargets() {
    EXPECT_TRUE(scene->solve(kTrue).converged());
    const VecX x = scene->positions();
    std::vector<Index> nodes;
    for (Index i = 0; i < scene->mesh().num_nodes(); i += 20) nodes.push_back(i);
    MatX3 targets(static_cast<Index>(nodes.size()), 3);
    for (size_t k = 0; k < nodes.size(); ++k) targets.row(static_cast<Index>(k)) = x.segment<3>(3 * nodes[k]).transpose();
    objective.add_term(std::make_shared<NodeTargets>(scene->mesh().num_nodes(),
                                                     Eigen::Map<VecXi>(nodes.data(), static_cast<Index>(nodes.size())),
                                                     targets, 1e4));
    EXPECT_TRUE(scene->solve_reference().converged());
  }
};

OptimizationResult run(OptimizerMethod method) {
  ReachableTargets t;
  ReducedProblem problem(*t.scene, t.objective);
  OptimizerOptions options;
  options.method = method;
  options.max_iterations = 300;
  options.error_tolerance = 1e-6;
  const OptimizationResult r = minimize(problem, VecX::Zero(4), options);
  // the scene is left at the result
  EXPECT_EQ(t.scene->theta(), r.theta);
  EXPECT_EQ(t.scene->positions(), r.x);
  EXPECT_TRUE((r.theta.array() >= t.scene->robot().lower_limits().array()).all() &&
              (r.theta.array() <= t.scene->robot().upper_limits().array()).all());
  EXPECT_GT(r.history.front().error, 1e-3);
  EXPECT_GE(r.statics_solves, r.iterations);
  return r;
}

class EachOptimizer : public ::testing::TestWithParam<OptimizerMethod> {};

TEST_P(EachOptimizer, ReachesReachableTargets) {
  const OptimizationResult r = run(GetParam());
  EXPECT_EQ(r.status, OptimizerStatus::CONVERGED) << r.brief_report();
  EXPECT_LT(r.mean_error, 1e-6) << r.brief_report();
  EXPECT_LT((r.theta - kTrue).cwiseAbs().maxCoeff(), 1e-3) << r.theta.transpose();
}

// Iterations to the 1e-6 m error tolerance when pinned: one more is allowed (the quasi-Newton
// methods took 6 before their structured model, and Levenberg-Marquardt's 3 since).
TEST(Optimizers, IterationCountsStayWhereTheyWere) {
  const struct {
    OptimizerMethod method;
    int pinned, allowed;
  } cases[] = {{OptimizerMethod::GAUSS_NEWTON, 3, 4}, {OptimizerMethod::IPOPT, 4, 5},
               {OptimizerMethod::BFGS, 3, 4}, {OptimizerMethod::LBFGS, 3, 4}};
  for (const auto& c : cases) {
    const OptimizationResult r = run(c.method);
    EXPECT_EQ(r.status, OptimizerStatus::CONVERGED) << r.brief_report();
    EXPECT_LE(r.iterations, c.allowed) << to_string(c.method) << " pinned at " << c.pinned << ": " << r.brief_report();
  }
}

// The same trial at 0.5 kTrue on two copies of the problem: evaluated whole on `a`, and only
// its first part (evaluate_trial) on `b`; fa and fb are the factorizations counted before.
struct WholeAndFirstPart {
  ReachableTargets a, b;
  ReducedProblem whole{*a.scene, a.objective}, parts{*b.scene, b.objective};
  const VecX theta = 0.5 * kTrue;
  double f_whole = 0.0, f_parts = 0.0;
  VecX g_whole, g_parts;
  const long fa = a.scene->factorizations(), fb = b.scene->factorizations();
  const bool whole_evaluated = whole.evaluate(theta, &f_whole, &g_whole, true);
  const bool first_part_evaluated = parts.evaluate_trial(theta, &f_parts);
};

// A line-search trial in two parts gives evaluate()'s value and gradient, bit for bit, and a
// trial that is never finished (rejected) costs no factorization at its solution.
TEST(ReducedProblem, TrialsInTwoPartsMatchEvaluateAndDeferTheFactorization) {
  WholeAndFirstPart t;
  ASSERT_TRUE(t.whole_evaluated);
  ASSERT_TRUE(t.first_part_evaluated);
  EXPECT_EQ(t.f_parts, t.f_whole);
  EXPECT_EQ(t.b.scene->factorizations() - t.fb, t.a.scene->factorizations() - t.fa - 1);  // none at the solution yet
  EXPECT_FALSE(t.b.scene->solver().has_exact_factorization());
  EXPECT_FALSE(t.b.scene->solver().defers_final_factorization());  // for the trial's solve only
  ASSERT_TRUE(t.parts.finish_trial(&t.g_parts));
  EXPECT_EQ(t.b.scene->factorizations() - t.fb, t.a.scene->factorizations() - t.fa);
  EXPECT_EQ((t.g_parts - t.g_whole).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(t.b.scene->positions(), t.a.scene->positions());
}

// After a rejected trial the line search goes back to the current state, whose factorization
// was kept: the next trial costs what it would have cost first, and finds the same equilibrium.
TEST(ReducedProblem, RejectedTrialLeavesTheCurrentFactorizationForTheNext) {
  ReachableTargets a, b;
  ReducedProblem first(*a.scene, a.objective), second(*b.scene, b.objective);
  const VecX theta0 = a.scene->theta(), x0 = a.scene->positions();
  ASSERT_TRUE(a.scene->solver().has_exact_factorization());
  double f = 0.0, f_rejected = 0.0;
  ASSERT_TRUE(second.evaluate_trial(kTrue, &f_rejected));  // rejected: back to the current state
  b.scene->set_state(theta0, x0);
  EXPECT_TRUE(b.scene->solver().has_exact_factorization());
  const long fa = a.scene->factorizations(), fb = b.scene->factorizations();
  const VecX shorter = 0.5 * kTrue;
  ASSERT_TRUE(first.evaluate_trial(shorter, &f));
  ASSERT_TRUE(second.evaluate_trial(shorter, &f_rejected));
  EXPECT_EQ(b.scene->factorizations() - fb, a.scene->factorizations() - fa);
  EXPECT_EQ(f_rejected, f);
  EXPECT_EQ(b.scene->positions(), a.scene->positions());
}

// While a reduced problem exists its scene's solver accepts adopted factorizations; nested
// problems (Ipopt's cost problem inside minimize) leave it as they found it.
TEST(ReducedProblem, AcceptsAdoptedFactorizationsWhileItLives) {
  ReachableTargets t;
  EXPECT_FALSE(t.scene->solver().accepts_adopted());
  {
    ReducedProblem outer(*t.scene, t.objective);
    EXPECT_TRUE(t.scene->solver().accepts_adopted());
    { ReducedProblem inner(*t.scene, t.objective); }
    EXPECT_TRUE(t.scene->solver().accepts_adopted());
  }
  EXPECT_FALSE(t.scene->solver().accepts_adopted());
}

// A trial finished with `adopt` keeps the factorization Newton made at its start: no
// factorization at its solution, the same equilibrium, a gradient within the Hessian's change
// over the last step; confirm_stable() then makes and checks the exact one.
TEST(ReducedProblem, AnAdoptedTrialCostsNoFactorizationAtItsSolution) {
  WholeAndFirstPart t;
  ASSERT_TRUE(t.whole_evaluated);
  ASSERT_TRUE(t.first_part_evaluated);
  ASSERT_TRUE(t.parts.finish_trial(&t.g_parts, true));
  EXPECT_TRUE(t.b.scene->solver().factorization_adopted());
  EXPECT_EQ(t.b.scene->factorizations() - t.fb, t.a.scene->factorizations() - t.fa - 1);
  EXPECT_EQ(t.f_parts, t.f_whole);
  EXPECT_EQ(t.b.scene->positions(), t.a.scene->positions());
  const double error = (t.g_parts - t.g_whole).norm() / t.g_whole.norm();
  EXPECT_GT(error, 0.0);
  EXPECT_LT(error, 1e-3);
  // dx/dtheta from the adopted factorization, remembered as such: not the exact one asked for later
  const MatX S_exact = t.a.scene->sensitivity(), S_adopted = t.b.scene->sensitivity();
  EXPECT_GT((S_adopted - S_exact).norm(), 0.0);
  EXPECT_LT((S_adopted - S_exact).norm(), 1e-2 * S_exact.norm());
  const long before = t.b.scene->factorizations();
  EXPECT_TRUE(t.parts.confirm_stable());
  EXPECT_EQ(t.b.scene->factorizations(), before + 1);
  EXPECT_FALSE(t.b.scene->solver().factorization_adopted());
  EXPECT_TRUE(t.parts.confirm_stable());  // exact now: nothing more to do
  EXPECT_EQ(t.b.scene->factorizations(), before + 1);
  EXPECT_LT((t.parts.gradient() - t.g_whole).norm(), 1e-9 * t.g_whole.norm());
  EXPECT_LT((t.b.scene->sensitivity() - S_exact).norm(), 1e-9 * S_exact.norm());
}

// confirm_stable() checks exactly whatever is held: also where a rejected trial's return has
// dropped the adopted factorization (nothing kept), so no state is left certified by adoption alone.
TEST(ReducedProblem, ConfirmStableChecksAStateWhoseAdoptedFactorizationWasDropped) {
  ReachableTargets t;
  StaticsOptions options = t.scene->solver().options();
  options.keep_factorization = false;
  t.scene->solver().set_options(options);
  ReducedProblem problem(*t.scene, t.objective);
  double f = 0.0, f_other = 0.0;
  VecX g;
  ASSERT_TRUE(problem.evaluate_trial(0.5 * kTrue, &f));
  ASSERT_TRUE(problem.finish_trial(&g, true));
  ASSERT_TRUE(t.scene->solver().factorization_adopted());
  const VecX theta = t.scene->theta(), x = t.scene->positions();
  ASSERT_TRUE(problem.evaluate_trial(0.6 * kTrue, &f_other));  // rejected: back to the accepted state
  t.scene->set_state(theta, x);
  EXPECT_FALSE(t.scene->solver().factorization_adopted());
  EXPECT_FALSE(t.scene->solver().has_exact_factorization());
  const long before = t.scene->factorizations();
  EXPECT_TRUE(problem.confirm_stable());
  EXPECT_EQ(t.scene->factorizations(), before + 1);
  EXPECT_TRUE(t.scene->solver().has_exact_factorization());
  EXPECT_TRUE(t.scene->solver().accepts_adopted());  // the problem's setting is back
}

// Levenberg-Marquardt adopts its accepted trials' factorizations: fewer factorizations, the same
// result, and the scene left with the exact factorization at it (checked stable), as without.
// Levenberg-Marquardt to 1e-7 m on ReachableTargets.
OptimizerOptions lm_options() {
  OptimizerOptions o;
  o.method = OptimizerMethod::GAUSS_NEWTON;
  o.error_tolerance = 1e-7;
  return o;
}

TEST(Optimizers, LevenbergMarquardtAdoptsAndEndsOnTheExactFactorization) {
  auto solve_with = [](double contraction) {
    ReachableTargets t;
    StaticsOptions options = t.scene->solver().options();
    options.adopt_contraction = contraction;
    t.scene->solver().set_options(options);
    OptimizationResult r;
    {
      ReducedProblem problem(*t.scene, t.objective);
      r = minimize(problem, VecX::Zero(4), lm_options());
      EXPECT_FALSE(t.scene->solver().factorization_adopted());
      EXPECT_TRUE(t.scene->solver().has_exact_factorization());
    }
    EXPECT_TRUE(t.scene->solver().has_exact_factorization());
    return r;
  };
  const OptimizationResult off = solve_with(0.0), on = solve_with(StaticsOptions{}.adopt_contraction);
  ASSERT_EQ(off.status, OptimizerStatus::CONVERGED) << off.brief_report();
  ASSERT_EQ(on.status, OptimizerStatus::CONVERGED) << on.brief_report();
  EXPECT_LT(on.factorizations, off.factorizations);
  EXPECT_LT((on.theta - off.theta).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_LT(on.mean_error, 1e-7);
}

// The residuals' second derivative along a direction, from the equilibrium's second-order
// expansion, against second differences of the residuals at re-solved equilibria (node targets:
// residuals linear in x, so what is left is path_derivatives' own error: 2.4e-5 relative here).
TEST(ReducedProblem, ResidualAccelerationIsTheSecondDerivativeAlongTheEquilibriumPath) {
  StaticsOptions tight;
  tight.relative_tolerance = 1e-10;  // second differences of re-solved equilibria
  auto scene = bar_scene(1.0, true, tight);
  const VecX bent = (VecX(4) << 0.3, -0.2, 0.25, 0.15).finished();
  ASSERT_TRUE(scene->solve(bent).converged());
  const VecX x = scene->positions();
  VecXi nodes(3);
  nodes << 5, 60, 100;
  MatX3 targets(3, 3);
  for (Index k = 0; k < 3; ++k) targets.row(k) = x.segment<3>(3 * nodes[k]).transpose() + Vec3(0.01, -0.02, 0.015).transpose();
  Objective objective;
  objective.add_term(std::make_shared<NodeTargets>(scene->mesh().num_nodes(), nodes, targets, 1e4));
  ReducedProblem problem(*scene, objective);
  const VecX d = (VecX(4) << 0.05, -0.08, 0.1, 0.03).finished();
  const long factorizations = (scene->sensitivity(), scene->factorizations());
  PathExpansion expansion;
  const VecX r2 = problem.residual_acceleration(d, &expansion);
  // no solve, no factorization, the state as it was; the equilibrium's own acceleration along d
  EXPECT_EQ(scene->factorizations(), factorizations);
  EXPECT_EQ(scene->theta(), bent);
  EXPECT_EQ(scene->positions(), x);
  EXPECT_EQ(expansion.acceleration, scene->path_derivatives(d).acceleration);
  EXPECT_EQ(expansion.theta, bent);
  EXPECT_EQ(expansion.dtheta, d);
  const double e = 0.05;
  ASSERT_TRUE(scene->solve(bent + e * d).converged());
  const VecX plus = problem.residuals();
  scene->set_state(bent, x);
  ASSERT_TRUE(scene->solve(bent - e * d).converged());
  const VecX minus = problem.residuals();
  scene->set_state(bent, x);
  const VecX second = (plus + minus - 2.0 * problem.residuals()) / (e * e);
  ASSERT_GT(second.norm(), 1e-3 * problem.residuals().norm());  // the path is curved
  EXPECT_LT((r2 - second).norm(), 2e-4 * second.norm()) << r2.transpose() << "\n" << second.transpose();
  EXPECT_THROW(problem.residual_acceleration(VecX::Zero(3)), std::invalid_argument);
  EXPECT_THROW(problem.residual_acceleration(VecX::Constant(4, std::nan(""))), std::invalid_argument);
  // a term whose residual is the scene's own state's (the softest mode) has none to offer
  Objective guarded = objective;
  guarded.add_term(std::make_shared<StabilityBarrier>(scene, 100.0, 1.0));
  EXPECT_FALSE(guarded.residuals_at_any_state());
  ReducedProblem with_barrier(*scene, guarded);
  EXPECT_EQ(with_barrier.residual_acceleration(d).size(), 0);
  EXPECT_EQ(scene->positions(), x);
}

// A trial offered the equilibrium's expansion along its own step starts where it would have
// started computing that itself (the same equilibrium, bit for bit); a different expansion
// moves the start (the same equilibrium within the statics tolerance, other bits); one along
// another step, from other joint angles or not finite is not used.
TEST(ShapeScene, TrialTakesAnOfferedExpansionForItsStartWhereItServes) {
  ReachableTargets plain, offered;
  const VecX theta0 = plain.scene->theta(), x0 = plain.scene->positions();
  const VecX theta = 0.5 * kTrue, d = theta - theta0;
  const PathExpansion along{theta0, d, offered.scene->path_derivatives(d).acceleration};
  ASSERT_TRUE(plain.scene->solve_trial(theta).converged());
  const VecX reference = plain.scene->positions();
  auto solve_offered = [&](const PathExpansion& e) {
    offered.scene->set_state(theta0, x0);
    EXPECT_TRUE(offered.scene->solve_trial(theta, &e).converged());
    return offered.scene->positions();
  };
  EXPECT_EQ(solve_offered(along), reference);
  const PathExpansion halved{theta0, d, 0.5 * along.acceleration};
  const VecX moved = solve_offered(halved);
  EXPECT_NE(moved, reference);
  EXPECT_LT((moved - reference).cwiseAbs().maxCoeff(), 1e-6);
  const PathExpansion other_step{theta0, 1.1 * d, 0.5 * along.acceleration};
  const PathExpansion other_angles{theta0 + VecX::Constant(4, 1e-3), d, 0.5 * along.acceleration};
  const PathExpansion not_finite{theta0, d, VecX::Constant(along.acceleration.size(), std::nan(""))};
  const PathExpansion wrong_size{theta0, d, VecX::Zero(3)};
  for (const PathExpansion* e : {&other_step, &other_angles, &not_finite, &wrong_size})
    EXPECT_EQ(solve_offered(*e), reference);
  // offered to that trial only: a plain trial after it starts as a fresh scene's
  solve_offered(halved);
  offered.scene->set_state(theta0, x0);
  ASSERT_TRUE(offered.scene->solve_trial(theta).converged());
  EXPECT_EQ(offered.scene->positions(), reference);
}

OptimizationResult lm_on_reachable(bool geodesic, double max_ratio = OptimizerOptions{}.max_acceleration_ratio) {
  ReachableTargets t;
  ReducedProblem problem(*t.scene, t.objective);
  OptimizerOptions o = lm_options();
  o.geodesic_acceleration = geodesic;
  o.max_acceleration_ratio = max_ratio;
  return minimize(problem, VecX::Zero(4), o);
}

// Geodesic acceleration changes Levenberg-Marquardt's steps, not what it reaches; with a bound
// no correction meets it is Levenberg-Marquardt as before, bit for bit (the trials' starts and
// the gain ratios included); the bound is checked.
TEST(Optimizers, GeodesicAccelerationReachesWhatLevenbergMarquardtReaches) {
  const OptimizationResult off = lm_on_reachable(false), on = lm_on_reachable(true);
  ASSERT_EQ(off.status, OptimizerStatus::CONVERGED) << off.brief_report();
  ASSERT_EQ(on.status, OptimizerStatus::CONVERGED) << on.brief_report();
  EXPECT_NE(on.theta, off.theta);  // it corrected some step
  EXPECT_LE(on.iterations, off.iterations);
  EXPECT_LT((on.theta - kTrue).cwiseAbs().maxCoeff(), 1e-3);
  const OptimizationResult never = lm_on_reachable(true, 1e-300);
  EXPECT_EQ(never.theta, off.theta);
  EXPECT_EQ(never.iterations, off.iterations);
  EXPECT_EQ(never.factorizations, off.factorizations);
  for (double bad : {0.0, -1.0, std::nan(""), std::numeric_limits<double>::infinity()}) {
    OptimizerOptions o;
    o.max_acceleration_ratio = bad;
    std::string why;
    EXPECT_FALSE(o.is_valid(&why)) << bad;
    EXPECT_NE(why.find("max_acceleration_ratio"), std::string::npos) << why;
  }
}

// A corrected step stays within max_step, as every step does.
TEST(Optimizers, GeodesicAccelerationKeepsStepsWithinMaxStep) {
  ReachableTargets t;
  ReducedProblem problem(*t.scene, t.objective);
  OptimizerOptions o = lm_options();
  o.max_step = 0.02;
  auto lm = make_theta_optimizer(o);
  ASSERT_TRUE(lm->start(problem, VecX::Zero(4)));
  for (int it = 0; it < 30; ++it) {
    const VecX before = lm->theta();
    const OptimizerStatus s = lm->step(problem);
    EXPECT_LE((lm->theta() - before).cwiseAbs().maxCoeff(), o.max_step * (1 + 1e-12)) << it;
    if (s != OptimizerStatus::MAX_ITERATIONS) break;
  }
  EXPECT_LT((lm->theta() - kTrue).cwiseAbs().maxCoeff(), 1e-3);
}

INSTANTIATE_TEST_SUITE_P(Methods, EachOptimizer,
                         ::testing::Values(OptimizerMethod::BFGS, OptimizerMethod::LBFGS, OptimizerMethod::GAUSS_NEWTON,
                                           OptimizerMethod::IPOPT),
                         [](const auto& info) { return std::string(to_string(info.param)); });

}  // namespace
}  // namespace pliant
