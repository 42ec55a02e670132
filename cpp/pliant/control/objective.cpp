#include "objective.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

namespace pliant {

void ObjectiveTerm::set_weight(double w) {
  if (!(w >= 0.0) || !std::isfinite(w)) throw_invalid(name(), ": weight must be non-negative and finite, got ", w);
  weight_ = w;
}

void Objective::add_term(std::shared_ptr<ObjectiveTerm> term) {
  if (!term) throw_invalid("Objective.add_term: term is null");
  terms_.push_back(std::move(term));
}

bool Objective::remove_term(const ObjectiveTerm* term) {
  auto it = std::find_if(terms_.begin(), terms_.end(), [&](const auto& t) { return t.get() == term; });
  if (it == terms_.end()) return false;
  terms_.erase(it);
  return true;
}

bool Objective::depends_on_x() const {
  return std::any_of(terms_.begin(), terms_.end(), [](const auto& t) { return t->depends_on_x(); });
}

double Objective::value(const VecX& x, const VecX& theta) const {
  double v = 0.0;
  for (const auto& t : terms_) v += t->value(x, theta);
  return v;
}

void Objective::gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const {
  gx = VecX::Zero(x.size());
  gtheta = VecX::Zero(theta.size());
  for (const auto& t : terms_) t->add_gradient(x, theta, gx, gtheta);
}

Index Objective::num_residuals() const {
  Index n = 0;
  for (const auto& t : terms_) n += t->num_residuals();
  return n;
}

VecX Objective::residuals(const VecX& x, const VecX& theta) const {
  VecX r(num_residuals());
  Index row = 0;
  for (const auto& t : terms_) {
    const Index k = t->num_residuals();
    if (k > 0) t->residuals(x, theta, r.segment(row, k));
    row += k;
  }
  return r;
}

bool Objective::residuals_at_any_state() const {
  for (const auto& t : terms_)
    if (t->num_residuals() > 0 && !t->residuals_at_any_state()) return false;
  return true;
}

MatX Objective::residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta) const {
  MatX J(num_residuals(), theta.size());
  Index row = 0;
  for (const auto& t : terms_) {
    const Index k = t->num_residuals();
    if (k > 0) t->residual_jacobian(x, theta, dx_dtheta, J.middleRows(row, k));
    row += k;
  }
  return J;
}

void Objective::add_theta_hessian(const VecX& theta, MatX& H) const {
  for (const auto& t : terms_) t->add_theta_hessian(theta, H);
}

std::vector<double> Objective::target_distances(const VecX& x) const {
  std::vector<double> d;
  for (const auto& t : terms_) t->target_distances(x, d);
  return d;
}

double Objective::mean_target_error(const VecX& x) const {
  const std::vector<double> d = target_distances(x);
  if (d.empty()) return std::numeric_limits<double>::quiet_NaN();
  return std::accumulate(d.begin(), d.end(), 0.0) / static_cast<double>(d.size());
}

}  // namespace pliant
