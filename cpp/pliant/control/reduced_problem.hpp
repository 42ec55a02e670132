#pragma once
/// @file
/// The reduced objective O(theta) = O(x(theta), theta) with its adjoint gradient.

#include <pliant/control/objective.hpp>
#include <pliant/control/shape_scene.hpp>

namespace pliant {

/// Evaluates O(x(theta), theta) on a scene: each evaluation is a (warm-started) statics solve.
///
/// While it exists, its scene's solver accepts adopted factorizations (StaticsSolver::
/// set_accept_adopted): a trial that finish_trial(g, true) accepts, whose last Newton step
/// converged well, keeps the factorization made before that step for its stability, dx/dtheta,
/// the gradient and the next trial's start, instead of factorizing at its solution
/// (StaticsOptions::adopt_contraction). confirm_stable() checks such a state exactly (minimize's
/// result gets that check). When the problem is gone, the scene's sensitivity() and the like
/// factorize the exact Hessian again. Problems on one scene must end in the reverse order of
/// their creation (as scoped objects do): each puts back the setting it found.
class ReducedProblem {
 public:
  ReducedProblem(ShapeScene& scene, const Objective& objective);
  ~ReducedProblem();
  ReducedProblem(const ReducedProblem&) = delete;
  ReducedProblem& operator=(const ReducedProblem&) = delete;

  /// Solve statics at theta and evaluate O and, when g is given, dO/dtheta = dO/dtheta|_x +
  /// (dF/dtheta)^T H^-1 dO/dx (one adjoint back-substitution). Returns false, leaving the scene
  /// at its previous state, when statics fails there. A `trial` point (a line-search or
  /// trust-region candidate) is solved without continuation.
  bool evaluate(ConstRef<VecX> theta, double* f, VecX* g, bool trial = false);
  /// A line-search trial in two parts, so a rejected trial costs no factorization at its
  /// solution and no gradient: evaluate_trial solves statics at theta (ShapeScene::solve_trial)
  /// and gives O; finish_trial, for a trial the line search accepts, checks that its
  /// equilibrium is stable and gives dO/dtheta. Each returns false where evaluate(theta, f, g,
  /// true) would have (statics failed, or an unstable equilibrium); the scene is then left at
  /// the trial's state, to be reset by the caller as after any rejected trial.
  /// With `adopt`, finish_trial may certify the trial by the factorization made before its last
  /// Newton step (see the class comment), which then also gives dx/dtheta and the gradient, both
  /// off by about the relative change of the Hessian over that step (1e-5 to 1e-3 on the default
  /// bar; the step, and with it the error, shrinks as the optimizer converges): for
  /// Levenberg-Marquardt, whose model takes J and g = J^T r from the same factorization. Not for
  /// the quasi-Newton methods, whose secant pairs are differences of gradients and Jacobians
  /// between iterates, which such errors blur (Fig. 5, L-BFGS: 17 -> 26 iterations).
  /// `expansion`: see ShapeScene::solve_trial.
  bool evaluate_trial(ConstRef<VecX> theta, double* f, const PathExpansion* expansion = nullptr);
  bool finish_trial(VecX* g, bool adopt = false);
  /// Whether the current state is a stable equilibrium by its exact Hessian, factorizing it
  /// unless that is held (see the class comment): the check an optimizer's result gets.
  bool confirm_stable();
  /// Gradient at the scene's current state (after a successful evaluate).
  VecX gradient();
  /// Stacked residuals and their theta-Jacobian (through dx/dtheta) at the current state.
  VecX residuals() const;
  MatX residual_jacobian();
  /// The residuals' second derivative d2/dt2 r(x(theta + t dtheta), theta + t dtheta) at t = 0
  /// (the directional second derivative geodesic acceleration needs), from the equilibrium's
  /// second-order expansion along dtheta (ShapeScene::path_derivatives: two force evaluations
  /// and a back-substitution, no statics solve) by central differences of the residuals along
  /// it, exact for residuals linear in x and theta (node targets). Empty where that expansion is
  /// not available (the Hessian there not positive definite, or every probe inverting an
  /// element, or not finite), where the scene does not hold the factorization at its state
  /// (which this would otherwise make), or where a term's residuals can only be evaluated at the
  /// scene's state (ObjectiveTerm::residuals_at_any_state: the stability barrier). The
  /// equilibrium's own expansion along dtheta goes to *expansion, if given (for a trial's
  /// second-order start, ShapeScene::solve_trial). @throws std::invalid_argument for a wrong
  /// size or non-finite dtheta, std::logic_error when the scene is not solved.
  VecX residual_acceleration(ConstRef<VecX> dtheta, PathExpansion* expansion = nullptr);
  /// PSD approximation of the theta-Hessian of the theta-only terms at the current state.
  MatX theta_hessian() const;
  /// Mean target error (m) at the current state; NaN without targets.
  double mean_error() const;
  double value() const;

  ShapeScene& scene() { return scene_; }
  const Objective& objective() const { return objective_; }
  /// The bounds optimizers project onto: the joint limits, narrowed by set_bounds.
  const VecX& lower() const { return lower_; }
  const VecX& upper() const { return upper_; }
  /// Narrow the bounds to [lower, upper] within the joint limits (a trust region, e.g. what the
  /// robot can follow soon); set_bounds of the joint limits themselves, or reset_bounds, undoes it.
  void set_bounds(ConstRef<VecX> lower, ConstRef<VecX> upper);
  void reset_bounds() { lower_ = joint_lower_; upper_ = joint_upper_; }
  const VecX& joint_lower() const { return joint_lower_; }
  const VecX& joint_upper() const { return joint_upper_; }
  /// theta clamped into the bounds.
  VecX clamp(ConstRef<VecX> theta) const { return theta.cwiseMax(lower_).cwiseMin(upper_); }

 private:
  ShapeScene& scene_;
  const Objective& objective_;
  VecX joint_lower_, joint_upper_;
  VecX lower_, upper_;
  bool accepted_adopted_before_;  // the solver's setting, put back at the end
};

}  // namespace pliant
