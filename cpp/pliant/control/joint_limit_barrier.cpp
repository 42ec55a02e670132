#include "joint_limit_barrier.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {

JointLimitBarrier::JointLimitBarrier(ConstRef<VecX> lower, ConstRef<VecX> upper, const Barrier& barrier)
    : lower_(lower), upper_(upper), barrier_(barrier) {
  PLIANT_CHECK_SIZE(upper.size(), lower.size(), "JointLimitBarrier: size of upper");
  for (Index k = 0; k < lower.size(); ++k)
    if (!(lower[k] < upper[k])) throw_invalid("JointLimitBarrier: joint ", k, " has lower >= upper");
  if (!(barrier.smoothing > 0.0) || !(barrier.stiffness >= 0.0))
    throw_invalid("JointLimitBarrier: barrier needs smoothing > 0 and stiffness >= 0");
}

double JointLimitBarrier::value(const VecX&, const VecX& theta) const {
  double v = 0.0;
  for (Index k = 0; k < theta.size(); ++k)
    v += barrier_.value(theta[k] - lower_[k]) + barrier_.value(upper_[k] - theta[k]);
  return weight_ * v;
}

void JointLimitBarrier::add_gradient(const VecX&, const VecX& theta, VecX&, VecX& gtheta) const {
  for (Index k = 0; k < theta.size(); ++k)
    gtheta[k] += weight_ * (barrier_.derivative(theta[k] - lower_[k]) - barrier_.derivative(upper_[k] - theta[k]));
}

void JointLimitBarrier::add_theta_hessian(const VecX& theta, MatX& H) const {
  for (Index k = 0; k < theta.size(); ++k)
    H(k, k) += weight_ * (barrier_.second_derivative(theta[k] - lower_[k]) + barrier_.second_derivative(upper_[k] - theta[k]));
}

VecX JointLimitBarrier::margins(const VecX& theta) const {
  return (theta - lower_).cwiseMin(upper_ - theta);
}

}  // namespace pliant
