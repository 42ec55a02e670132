// Each optimizer on the two-arm bar: node targets taken from the equilibrium at a known theta
// are reached, within the limits, with the scene left at the result; and the iteration counts
// stay where they are (an optimizer that silently needs twice the iterations fails here).
#include "control/two_arm_bar.hpp"

#include <pliant/control/ipopt_optimizer.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>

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
TEST(Optimizers, LevenbergMarquardtAdoptsAndEndsOnTheExactFactorization) {
  auto solve_with = [](double contraction) {
    ReachableTargets t;
    StaticsOptions options = t.scene->solver().options();
    options.adopt_contraction = contraction;
    t.scene->solver().set_options(options);
    OptimizerOptions o;
    o.method = OptimizerMethod::GAUSS_NEWTON;
    o.error_tolerance = 1e-7;
    OptimizationResult r;
    {
      ReducedProblem problem(*t.scene, t.objective);
      r = minimize(problem, VecX::Zero(4), o);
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

INSTANTIATE_TEST_SUITE_P(Methods, EachOptimizer,
                         ::testing::Values(OptimizerMethod::BFGS, OptimizerMethod::LBFGS, OptimizerMethod::GAUSS_NEWTON,
                                           OptimizerMethod::IPOPT),
                         [](const auto& info) { return std::string(to_string(info.param)); });

}  // namespace
}  // namespace pliant
