#include "reduced_problem.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>
#include <stdexcept>

namespace pliant {

ReducedProblem::ReducedProblem(ShapeScene& scene, const Objective& objective)
    : scene_(scene),
      objective_(objective),
      joint_lower_(scene.robot().lower_limits()),
      joint_upper_(scene.robot().upper_limits()),
      lower_(joint_lower_),
      upper_(joint_upper_),
      accepted_adopted_before_(scene.solver().accepts_adopted()) {
  scene_.solver().set_accept_adopted(true);
}

ReducedProblem::~ReducedProblem() { scene_.solver().set_accept_adopted(accepted_adopted_before_); }

void ReducedProblem::set_bounds(ConstRef<VecX> lower, ConstRef<VecX> upper) {
  PLIANT_CHECK_SIZE(lower.size(), joint_lower_.size(), "ReducedProblem.set_bounds: size of lower");
  PLIANT_CHECK_SIZE(upper.size(), joint_upper_.size(), "ReducedProblem.set_bounds: size of upper");
  lower_ = lower.cwiseMax(joint_lower_).cwiseMin(joint_upper_);
  upper_ = upper.cwiseMin(joint_upper_).cwiseMax(lower_);
}

bool ReducedProblem::evaluate(ConstRef<VecX> theta, double* f, VecX* g, bool trial) {
  const bool at_state = scene_.solved() && theta == scene_.theta();
  if (!at_state && !scene_.solve(theta, !trial).converged()) return false;
  if (f != nullptr) *f = value();
  if (g != nullptr) *g = gradient();
  return true;
}

bool ReducedProblem::evaluate_trial(ConstRef<VecX> theta, double* f, const PathExpansion* expansion) {
  const bool at_state = scene_.solved() && theta == scene_.theta();
  if (!at_state && !scene_.solve_trial(theta, expansion).converged()) return false;
  *f = value();
  return true;
}

bool ReducedProblem::finish_trial(VecX* g, bool adopt) {
  if (!scene_.check_stable(adopt)) return false;
  *g = gradient();
  return true;
}

bool ReducedProblem::confirm_stable() {
  if (!scene_.solved()) return true;
  // whether or not the adopted factorization is still held (a rejected trial's return may have
  // dropped it): nothing to do where the exact one is held, one factorization where none is
  struct Exact {
    StaticsSolver& solver;
    const bool accepting = solver.accepts_adopted();
    explicit Exact(StaticsSolver& s) : solver(s) { solver.set_accept_adopted(false); }
    ~Exact() { solver.set_accept_adopted(accepting); }
  } exact{scene_.solver()};
  return scene_.check_stable();
}

double ReducedProblem::value() const { return objective_.value(scene_.positions(), scene_.theta()); }

VecX ReducedProblem::gradient() {
  VecX gx, gtheta;
  objective_.gradient(scene_.positions(), scene_.theta(), gx, gtheta);
  if (objective_.depends_on_x()) gtheta += scene_.adjoint(gx);
  return gtheta;
}

VecX ReducedProblem::residuals() const { return objective_.residuals(scene_.positions(), scene_.theta()); }

MatX ReducedProblem::residual_jacobian() {
  const MatX S = objective_.depends_on_x() ? scene_.sensitivity() : MatX::Zero(scene_.positions().size(), scene_.theta().size());
  return objective_.residual_jacobian(scene_.positions(), scene_.theta(), S);
}

VecX ReducedProblem::residual_acceleration(ConstRef<VecX> dtheta, PathExpansion* expansion) {
  PLIANT_CHECK_SIZE(dtheta.size(), scene_.theta().size(), "ReducedProblem.residual_acceleration: size of dtheta");
  if (!dtheta.allFinite()) throw_invalid("ReducedProblem.residual_acceleration: dtheta is not finite");
  if (!scene_.solved()) throw std::logic_error("ReducedProblem.residual_acceleration: solve the scene first");
  if (!objective_.residuals_at_any_state() || !scene_.solver().has_exact_factorization()) return VecX();
  EquilibriumPath path;
  try {
    path = scene_.path_derivatives(dtheta);
  } catch (const std::runtime_error&) {
    return VecX();
  }
  // along the quadratic x(t) = x + t velocity + t^2/2 acceleration: differences of residuals
  // over a tenth of the step, whose error (the residuals' fourth derivative, h^2 / 12) is small
  // beside the expansion's own
  constexpr double h = 0.1;
  const VecX& x = scene_.positions();
  const VecX& theta = scene_.theta();
  auto at = [&](double t) {
    return objective_.residuals(x + t * path.velocity + (0.5 * t * t) * path.acceleration, theta + t * dtheta);
  };
  VecX r2 = (at(h) - 2.0 * residuals() + at(-h)) / (h * h);
  if (!r2.allFinite() || !path.acceleration.allFinite()) return VecX();
  if (expansion != nullptr) *expansion = PathExpansion{theta, dtheta, std::move(path.acceleration)};
  return r2;
}

MatX ReducedProblem::theta_hessian() const {
  MatX H = MatX::Zero(scene_.theta().size(), scene_.theta().size());
  objective_.add_theta_hessian(scene_.theta(), H);
  return H;
}

double ReducedProblem::mean_error() const { return objective_.mean_target_error(scene_.positions()); }

}  // namespace pliant
