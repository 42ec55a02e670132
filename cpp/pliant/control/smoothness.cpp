#include "smoothness.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {

Smoothness::Smoothness(ConstRef<VecX> reference, double weight) {
  set_weight(weight);
  set_reference(reference);
}

void Smoothness::set_reference(ConstRef<VecX> reference) {
  if (!reference.allFinite()) throw_invalid("Smoothness: reference is not finite");
  reference_ = reference;
}

double Smoothness::value(const VecX&, const VecX& theta) const {
  PLIANT_CHECK_SIZE(theta.size(), reference_.size(), "Smoothness: size of theta");
  return 0.5 * weight_ * (theta - reference_).squaredNorm();
}

void Smoothness::add_gradient(const VecX&, const VecX& theta, VecX&, VecX& gtheta) const {
  gtheta += weight_ * (theta - reference_);
}

void Smoothness::add_theta_hessian(const VecX& theta, MatX& H) const {
  (void)theta;
  H.diagonal().array() += weight_;
}

}  // namespace pliant
