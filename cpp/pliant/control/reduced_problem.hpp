#pragma once
/// @file
/// The reduced objective O(theta) = O(x(theta), theta) with its adjoint gradient.

#include <pliant/control/objective.hpp>
#include <pliant/control/shape_scene.hpp>

namespace pliant {

/// Evaluates O(x(theta), theta) on a scene: each evaluation is a (warm-started) statics solve.
class ReducedProblem {
 public:
  ReducedProblem(ShapeScene& scene, const Objective& objective);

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
  bool evaluate_trial(ConstRef<VecX> theta, double* f);
  bool finish_trial(VecX* g);
  /// Gradient at the scene's current state (after a successful evaluate).
  VecX gradient();
  /// Stacked residuals and their theta-Jacobian (through dx/dtheta) at the current state.
  VecX residuals() const;
  MatX residual_jacobian();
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
};

}  // namespace pliant
