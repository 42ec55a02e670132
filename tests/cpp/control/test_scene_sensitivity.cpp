// The scene's sensitivity dx/dtheta and adjoint, and the reduced problem O(x(theta), theta) with
// its gradient and residual Jacobian, against central differences of re-solved statics.
#include "common/derivative_checks.hpp"
#include "control/two_arm_bar.hpp"

#include <pliant/control/joint_limit_barrier.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/reduced_problem.hpp>
#include <pliant/control/smoothness.hpp>
#include <pliant/control/stability_barrier.hpp>

#include <random>

namespace pliant {
namespace {

using testing::bar_scene;
using testing::fd_gradient;
using testing::fd_jacobian;
using testing::relative_error;

const VecX kBent = (VecX(4) << 0.1, 0.2, 0.05, -0.2).finished();

TEST(ShapeScene, SensitivityMatchesCentralDifferencesOfStatics) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const MatX S = scene->sensitivity();
  ASSERT_EQ(S.rows(), x.size());
  ASSERT_EQ(S.cols(), 4);
  const MatX F = scene->finite_difference_sensitivity(1e-6);
  for (int k = 0; k < 4; ++k) {
    ASSERT_GT(F.col(k).norm(), 1e-3) << k;  // every joint moves the bar
    EXPECT_LT(relative_error(S.col(k), F.col(k)), 1e-5) << k;
  }
  // the reference restores the state exactly
  EXPECT_EQ(scene->theta(), kBent);
  EXPECT_EQ(scene->positions(), x);
}

TEST(ShapeScene, AdjointIsTheTransposedSensitivity) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const MatX S = scene->sensitivity();
  std::mt19937 rng(7);
  std::normal_distribution<double> n;
  VecX g(S.rows());
  for (auto& v : g) v = n(rng);
  const VecX a = scene->adjoint(g);
  ASSERT_GT(a.norm(), 0.0);
  EXPECT_LT(relative_error(a, S.transpose() * g), 1e-10);
}

// The bar solved at kBent with equilibria far tighter than the default tolerance, for differences
// of re-solved statics over small steps: a state that already meets the default would hardly move.
std::shared_ptr<ShapeScene> tight_bent_scene() {
  StaticsOptions tight;
  tight.relative_tolerance = 1e-10;
  auto scene = bar_scene(1.0, true, tight);
  EXPECT_TRUE(scene->solve(kBent).converged());
  return scene;
}

TEST(ShapeScene, PathDerivativesMatchCentralDifferencesOfStatics) {
  auto scene = tight_bent_scene();  // second differences of re-solved equilibria
  ASSERT_EQ(scene->theta(), kBent);
  const VecX x = scene->positions();
  const VecX d = (VecX(4) << 0.05, -0.08, 0.1, 0.03).finished();
  const MatX S = scene->sensitivity();
  const long factorizations = scene->factorizations();
  const EquilibriumPath path = scene->path_derivatives(d);
  // no solve, no factorization, the state and its factorization as they were
  EXPECT_EQ(scene->factorizations(), factorizations);
  EXPECT_EQ(scene->theta(), kBent);
  EXPECT_EQ(scene->positions(), x);
  EXPECT_TRUE(scene->solver().has_exact_factorization());
  EXPECT_LT(relative_error(path.velocity, S * d), 1e-12);
  // x(theta + e d) + x(theta - e d) - 2 x = e^2 a + O(e^4): the error falls as e^2
  auto second_difference = [&](double e) {
    const VecX plus = scene->solve(kBent + e * d).converged() ? scene->positions() : VecX();
    scene->set_state(kBent, x);
    const VecX minus = scene->solve(kBent - e * d).converged() ? scene->positions() : VecX();
    scene->set_state(kBent, x);
    EXPECT_GT(plus.size() * minus.size(), 0);
    return VecX((plus + minus - 2.0 * x) / (e * e));
  };
  // the default h is accurate to O(h^2) (h = 0.1: about 1e-4 relative here), a smaller one better
  const VecX accurate = scene->path_derivatives(d, 0.01).acceleration;
  const double coarse = relative_error(accurate, second_difference(0.2));
  const double fine = relative_error(accurate, second_difference(0.05));
  ASSERT_GT(accurate.norm(), 0.05 * path.velocity.norm());  // the bar's path is curved
  EXPECT_LT(fine, 2e-5);
  EXPECT_LT(fine, 0.2 * coarse) << coarse << " " << fine;
  EXPECT_LT(relative_error(path.acceleration, accurate), 1e-3);
  // no motion, no acceleration; bad input is refused and leaves the state
  EXPECT_EQ(scene->path_derivatives(VecX::Zero(4)).acceleration.cwiseAbs().maxCoeff(), 0.0);
  EXPECT_THROW(scene->path_derivatives(VecX::Zero(3)), std::invalid_argument);
  EXPECT_THROW(scene->path_derivatives(VecX::Constant(4, std::nan(""))), std::invalid_argument);
  EXPECT_THROW(scene->path_derivatives(d, 0.0), std::invalid_argument);
  EXPECT_EQ(scene->positions(), x);
  EXPECT_TRUE(scene->solver().has_exact_factorization());
}

// dx/dtheta and the force are remembered at a state for the predictions; they are the state's and
// the parameters' of the moment, never an earlier one's
TEST(ShapeScene, WhatIsRememberedAtAStateFollowsTheStateAndTheParameters) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const VecX d = (VecX(4) << 0.05, -0.08, 0.1, 0.03).finished();
  const MatX S = scene->sensitivity();
  const long factorizations = scene->factorizations();
  EXPECT_EQ(scene->sensitivity(), S);
  EXPECT_EQ(scene->factorizations(), factorizations);
  // a fresh scene at the same state knows nothing yet: the same answers, computed
  auto fresh = [&](const ShapeScene& from) {
    auto t = from.twin();
    EXPECT_TRUE(t->solved());
    return t;
  };
  auto same = fresh(*scene);
  const EquilibriumPath computed = same->path_derivatives(d);  // before its sensitivity: by back-substitution
  EXPECT_LT(relative_error(computed.velocity, S * d), 1e-12);
  EXPECT_LT(relative_error(same->sensitivity(), S), 1e-12);
  EXPECT_LT(relative_error(computed.acceleration, scene->path_derivatives(d).acceleration), 1e-10);
  // elsewhere and back: recomputed there, the same
  ASSERT_TRUE(scene->solve(kBent + d).converged());
  const MatX elsewhere = scene->sensitivity();
  EXPECT_GT(relative_error(elsewhere, S), 1e-4);
  scene->set_state(kBent, x);
  EXPECT_LT(relative_error(scene->sensitivity(), S), 1e-12);
  // stiffer grips: another equilibrium, another dx/dtheta and force, not the remembered ones
  SceneParameters p = scene->parameters();
  p.grip_stiffness *= 2.0;
  ASSERT_TRUE(scene->set_parameters(p).converged());
  const MatX stiffer = scene->sensitivity();
  EXPECT_GT(relative_error(stiffer, S), 1e-4);
  auto other = fresh(*scene);
  EXPECT_LT(relative_error(other->sensitivity(), stiffer), 1e-12);
  EXPECT_LT(relative_error(other->path_derivatives(d).acceleration, scene->path_derivatives(d).acceleration), 1e-10);
  // nodes fixed through the solver: their rows of dx/dtheta are zero from then on
  const VecXi fixed = (VecXi(2) << 5, 40).finished();
  MatX3 at(2, 3);
  for (int k = 0; k < 2; ++k) at.row(k) = scene->positions().segment<3>(3 * fixed[k]).transpose();
  scene->solver().set_fixed_nodes(fixed, at);
  const MatX held = scene->sensitivity();
  for (int k = 0; k < 2; ++k) EXPECT_EQ(held.middleRows<3>(3 * fixed[k]).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT(stiffer.middleRows<3>(3 * fixed[0]).cwiseAbs().maxCoeff(), 0.0);
}

TEST(ShapeScene, SecondOrderStartReachesTheSameEquilibriumWithFewerFactorizations) {
  const VecX step = (VecX(4) << 0.06, -0.04, 0.08, 0.05).finished();
  auto solve_after_step = [&](int order) {
    StaticsOptions options;
    options.prediction_order = order;
    auto scene = bar_scene(1.0, true, options);
    EXPECT_TRUE(scene->solve(kBent).converged());
    scene->sensitivity();  // the exact factorization at kBent held, as after an optimizer's iteration
    const StaticsSummary s = scene->solve(kBent + step, false);
    EXPECT_TRUE(s.converged());
    return std::make_pair(s, VecX(scene->positions()));
  };
  const auto [first, x1] = solve_after_step(1);
  const auto [second, x2] = solve_after_step(2);
  ASSERT_FALSE(first.residual_history.empty());
  ASSERT_FALSE(second.residual_history.empty());
  // the start is off by O(|step|^3) rather than O(|step|^2)
  EXPECT_LT(second.residual_history.front(), 0.1 * first.residual_history.front());
  EXPECT_LT(second.factorizations, first.factorizations);
  EXPECT_LT((x2 - x1).cwiseAbs().maxCoeff(), 1e-6);
}

TEST(ShapeScene, AnInvertedPredictionStartsTheSolveWhereTheSceneIs) {
  // a 5 rad shoulder swing: both the first- and the second-order start invert elements; the
  // solver refuses that start and Newton goes from the equilibrium the scene holds
  const VecX step = (VecX(4) << 5.0, 0.0, 0.0, 0.0).finished();
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const MatX S = scene->sensitivity();
  const EquilibriumPath path = scene->path_derivatives(step);
  ASSERT_FALSE(scene->problem().is_admissible(x + S * step, nullptr));
  ASSERT_FALSE(scene->problem().is_admissible(x + S * step + 0.5 * path.acceleration, nullptr));
  const StaticsSummary s = scene->solve(kBent + step, false);
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_EQ(scene->theta(), kBent + step);
  // its first residual is the force at the old equilibrium with the grips moved
  auto at_old = bar_scene();
  at_old->set_state(kBent + step, x);
  const VecX g = at_old->problem().gradient(x);
  double force = 0.0;
  for (Index i = 0; i < g.size() / 3; ++i) force = std::max(force, g.segment<3>(3 * i).norm());
  ASSERT_FALSE(s.residual_history.empty());
  EXPECT_NEAR(s.residual_history.front(), force, 1e-12 * force);
}

TEST(ShapeScene, AFailedSolveKeepsTheLastConvergedState) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const long solves = scene->statics_solves();
  scene->set_interrupt([] { return true; });
  const StaticsSummary failed = scene->solve(VecX::Constant(4, 0.3));
  EXPECT_FALSE(failed.converged());
  EXPECT_EQ(scene->theta(), kBent);
  EXPECT_EQ(scene->positions(), x);
  EXPECT_GT(scene->statics_solves(), solves);
  scene->set_interrupt({});
  EXPECT_THROW(scene->solve(VecX::Constant(3, 0.0)), std::invalid_argument);
  EXPECT_THROW(scene->solve(VecX::Constant(4, std::nan(""))), std::invalid_argument);
  EXPECT_EQ(scene->positions(), x);
}

// node targets, a centre-line-like pull on three more nodes, an active joint-limit barrier and
// smoothness: x-dependent and theta-only terms together
struct TargetsObjective {
  Objective objective;
  explicit TargetsObjective(const ShapeScene& scene) {
    const VecXi nodes = (VecXi(3) << testing::middle_node(scene), 7, 100).finished();
    MatX3 targets(3, 3);
    for (int k = 0; k < 3; ++k)
      targets.row(k) = scene.mesh().rest_positions().row(nodes[k]) + Eigen::RowVector3d(0.005, -0.01, 0.03);
    objective.add_term(std::make_shared<NodeTargets>(scene.mesh().num_nodes(), nodes, targets, 50.0));
    objective.add_term(std::make_shared<JointLimitBarrier>(VecX::Constant(4, -0.15), VecX::Constant(4, 0.15),
                                                           Barrier{10.0, 0.1, 0.03}));
    objective.add_term(std::make_shared<Smoothness>(VecX::Zero(4), 0.01));
  }
};

TEST(ReducedProblem, GradientMatchesCentralDifferencesOfTheReducedValue) {
  auto scene = bar_scene();
  const TargetsObjective o(*scene);
  ReducedProblem problem(*scene, o.objective);
  double f = 0.0;
  VecX g;
  ASSERT_TRUE(problem.evaluate(kBent, &f, &g));
  ASSERT_GT(f, 0.0);
  // the joint-limit barrier is engaged here (joints 1 and 3 are past 0.05 rad from +-0.15)
  ASSERT_GT(o.objective.terms()[1]->value(scene->positions(), kBent), 0.0);
  auto reduced = [&](const VecX& q) {
    double v = 0.0;
    EXPECT_TRUE(problem.evaluate(q, &v, nullptr));
    return v;
  };
  const VecX fd = fd_gradient(reduced, kBent, 1e-6);
  ASSERT_GT(g.cwiseAbs().minCoeff(), 1e-4 * g.norm()) << g.transpose();
  EXPECT_LT(relative_error(g, fd), 1e-5) << g.transpose() << "\n" << fd.transpose();
}

TEST(ReducedProblem, ResidualJacobianMatchesCentralDifferences) {
  auto scene = bar_scene();
  const TargetsObjective o(*scene);
  ReducedProblem problem(*scene, o.objective);
  ASSERT_TRUE(problem.evaluate(kBent, nullptr, nullptr));
  const MatX J = problem.residual_jacobian();
  ASSERT_EQ(J.rows(), 9);
  auto residuals = [&](const VecX& q) {
    EXPECT_TRUE(problem.evaluate(q, nullptr, nullptr));
    return problem.residuals();
  };
  const MatX fd = fd_jacobian(residuals, kBent, 1e-6);
  ASSERT_GT(J.norm(), 0.0);
  EXPECT_LT(relative_error(J, fd), 1e-5) << J << "\n\n" << fd;
  // Gauss-Newton's model gradient J^T r equals the x-dependent part of the adjoint gradient
  ASSERT_TRUE(problem.evaluate(kBent, nullptr, nullptr));
  Objective targets_only;
  targets_only.add_term(o.objective.terms()[0]);
  ReducedProblem node_problem(*scene, targets_only);
  EXPECT_LT(relative_error(J.transpose() * problem.residuals(), node_problem.gradient()), 1e-10);
}

TEST(ReducedProblem, BoundsStayWithinTheJointLimits) {
  auto scene = bar_scene();
  Objective empty;
  ReducedProblem problem(*scene, empty);
  problem.set_bounds(VecX::Constant(4, -5.0), VecX::Constant(4, 0.1));
  EXPECT_EQ(problem.lower(), problem.joint_lower());
  EXPECT_EQ(problem.upper(), VecX::Constant(4, 0.1));
  EXPECT_EQ(problem.clamp(VecX::Constant(4, 2.0)), VecX::Constant(4, 0.1));
  problem.reset_bounds();
  EXPECT_EQ(problem.upper(), problem.joint_upper());
  EXPECT_THROW(problem.set_bounds(VecX::Zero(3), VecX::Zero(4)), std::invalid_argument);
}

TEST(StabilityBarrier, ReducedGradientMatchesCentralDifferences) {
  auto scene = tight_bent_scene();  // differences of 1e-5 rad
  ASSERT_EQ(scene->theta(), kBent);
  const double margin = scene->stability_margin();
  ASSERT_GT(margin, 0.0);
  auto term = std::make_shared<StabilityBarrier>(scene, 2.0 * margin, 1e-6);  // engaged here
  ASSERT_TRUE(term->active(scene->positions()));
  Objective objective;
  objective.add_term(term);
  ReducedProblem problem(*scene, objective);
  double f = 0.0;
  VecX g;
  ASSERT_TRUE(problem.evaluate(kBent, &f, &g));
  ASSERT_GT(f, 0.0);
  const VecX x0 = scene->positions();
  // each difference from the same state: the softest mode is that of the solved state
  auto reduced = [&](const VecX& q) {
    scene->set_state(kBent, x0);
    double v = 0.0;
    EXPECT_TRUE(problem.evaluate(q, &v, nullptr));
    return v;
  };
  const VecX fd = fd_gradient(reduced, kBent, 1e-5);
  ASSERT_GT(g.norm(), 0.0);
  EXPECT_LT(relative_error(g, fd), 1e-4) << g.transpose() << "\n" << fd.transpose();
  EXPECT_THROW(StabilityBarrier(scene, -1.0, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
