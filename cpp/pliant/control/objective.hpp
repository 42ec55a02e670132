#pragma once
/// @file
/// Control objectives O(x, theta): terms with values and derivatives in x and theta (and a
/// least-squares residual form where they have one), summed by Objective.

#include <pliant/common/types.hpp>

#include <memory>
#include <string>
#include <vector>

namespace pliant {

/// One term of a control objective. x is the flat 3n vector of node positions (m), theta the
/// joint angles (rad). Terms carry their weight: value() and the derivatives include it.
class ObjectiveTerm {
 public:
  virtual ~ObjectiveTerm() = default;
  virtual std::string name() const = 0;
  /// Whether the term depends on x (and so needs the sensitivity / adjoint).
  virtual bool depends_on_x() const = 0;
  virtual double value(const VecX& x, const VecX& theta) const = 0;
  /// gx += dO/dx (size 3n), gtheta += dO/dtheta (size nq).
  virtual void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const = 0;

  /// Least-squares form O = 1/2 |r|^2: number of residuals (0 when the term has none).
  virtual Index num_residuals() const { return 0; }
  /// r (size num_residuals()).
  virtual void residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const { (void)x; (void)theta; (void)r; }
  /// Total dr/dtheta = dr/dx dx_dtheta + dr/dtheta (num_residuals() x nq).
  virtual void residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const {
    (void)x; (void)theta; (void)dx_dtheta; (void)J;
  }
  /// Whether residuals() is a function of (x, theta) alone, so it can be evaluated at states the
  /// scene is not at (the probes of ReducedProblem::residual_acceleration); false for a term that
  /// reads the scene's own state there (StabilityBarrier: the softest mode at the equilibrium).
  /// A term that reads anything of the scene's must say false here: it would otherwise be
  /// evaluated, silently wrong, at states the scene is not at.
  virtual bool residuals_at_any_state() const { return true; }
  /// H += a positive semi-definite (Gauss-Newton) approximation of d2O/dtheta2, for terms that
  /// depend on theta only and have no residual form (barriers, smoothness).
  virtual void add_theta_hessian(const VecX& theta, MatX& H) const { (void)theta; (void)H; }
  /// Append the distances (m) between what the term steers and its targets, for the error report.
  virtual void target_distances(const VecX& x, std::vector<double>& out) const { (void)x; (void)out; }

  double weight() const { return weight_; }
  /// @throws std::invalid_argument for a negative or non-finite weight.
  void set_weight(double w);

 protected:
  double weight_ = 1.0;
};

/// A weighted sum of terms.
class Objective {
 public:
  void add_term(std::shared_ptr<ObjectiveTerm> term);
  /// Remove a term (by identity); false when it was not there.
  bool remove_term(const ObjectiveTerm* term);
  const std::vector<std::shared_ptr<ObjectiveTerm>>& terms() const { return terms_; }
  bool depends_on_x() const;

  double value(const VecX& x, const VecX& theta) const;
  /// dO/dx (3n) and dO/dtheta (nq), overwritten.
  void gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const;
  Index num_residuals() const;
  VecX residuals(const VecX& x, const VecX& theta) const;
  /// Every term's residuals_at_any_state().
  bool residuals_at_any_state() const;
  MatX residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta) const;
  void add_theta_hessian(const VecX& theta, MatX& H) const;
  /// Mean of all target distances (m); NaN when no term has targets. The paper's error figure.
  double mean_target_error(const VecX& x) const;
  std::vector<double> target_distances(const VecX& x) const;

 private:
  std::vector<std::shared_ptr<ObjectiveTerm>> terms_;
};

}  // namespace pliant
