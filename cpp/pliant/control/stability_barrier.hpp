#pragma once
/// @file
/// A soft barrier that keeps the object away from buckling: O = b(lambda_min(x)), lambda_min the
/// softest eigenvalue of H v = lambda M v at the equilibrium (see solvers/stability.hpp).

#include <pliant/control/barrier.hpp>
#include <pliant/control/objective.hpp>
#include <pliant/control/shape_scene.hpp>

#include <memory>

namespace pliant {

/// The stability margin as a constraint lambda_min >= threshold (1/s^2), softened by the C^2
/// one-sided barrier. Its x-gradient is the Hellmann-Feynman derivative
/// d lambda / dx = grad_x (v^T H(x) v) for the M-normalised softest mode v, computed as the second
/// difference of the energy gradient along v (two gradient evaluations, no extra factorization);
/// the reduced gradient then comes through the adjoint like any x-dependent term. One residual
/// sqrt(2 b) for Gauss-Newton. Evaluated at the scene's current state only (where the optimizers
/// evaluate objectives): the modes come from the factorization statics holds there.
class StabilityBarrier final : public ObjectiveTerm {
 public:
  /// @param[in] threshold the smallest margin wanted (1/s^2, > 0); the barrier starts below it.
  /// @param[in] stiffness k of the barrier (objective units per (1/s^2)^2), > 0.
  /// @throws std::invalid_argument for a null scene or non-positive parameters.
  StabilityBarrier(std::shared_ptr<ShapeScene> scene, double threshold, double stiffness);
  std::string name() const override { return "stability_barrier"; }
  bool depends_on_x() const override { return true; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  Index num_residuals() const override { return 1; }
  void residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const override;
  bool residuals_at_any_state() const override { return false; }  // the softest mode at the scene's state
  void residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const override;
  /// The margin at x (1/s^2), and whether the barrier is engaged there.
  double margin(const VecX& x) const;
  bool active(const VecX& x) const { return margin(x) < barrier_.activation; }
  const Barrier& barrier() const { return barrier_; }

 private:
  void update(const VecX& x) const;  // modes and d lambda / dx at x, cached
  std::shared_ptr<ShapeScene> scene_;
  Barrier barrier_;
  mutable VecX cached_x_, dlambda_dx_;
  mutable double lambda_ = 0.0;
};

}  // namespace pliant
