#pragma once
/// @file
/// Smoothness toward a previous configuration: O = w/2 |theta - theta_prev|^2 (damps jumps while
/// the user drags targets).

#include <pliant/control/objective.hpp>

namespace pliant {

class Smoothness final : public ObjectiveTerm {
 public:
  Smoothness(ConstRef<VecX> reference, double weight);
  std::string name() const override { return "smoothness"; }
  bool depends_on_x() const override { return false; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  void add_theta_hessian(const VecX& theta, MatX& H) const override;
  void set_reference(ConstRef<VecX> reference);
  const VecX& reference() const { return reference_; }

 private:
  VecX reference_;
};

}  // namespace pliant
