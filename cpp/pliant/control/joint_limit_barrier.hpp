#pragma once
/// @file
/// Joint limits as soft barriers: O = sum_k b(theta_k - lower_k) + b(upper_k - theta_k).

#include <pliant/control/barrier.hpp>
#include <pliant/control/objective.hpp>

namespace pliant {

class JointLimitBarrier final : public ObjectiveTerm {
 public:
  /// @param[in] lower, upper limits (rad), lower < upper. @param[in] barrier its parameters
  /// (activation and smoothing in rad). Defaults: active within 0.1 rad of a limit.
  JointLimitBarrier(ConstRef<VecX> lower, ConstRef<VecX> upper, const Barrier& barrier = default_barrier());
  static Barrier default_barrier() { return Barrier{100.0, 0.1, 0.05}; }

  std::string name() const override { return "joint_limit_barrier"; }
  bool depends_on_x() const override { return false; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  void add_theta_hessian(const VecX& theta, MatX& H) const override;
  /// Distance of each joint to its nearest limit (rad; negative outside).
  VecX margins(const VecX& theta) const;
  const Barrier& barrier() const { return barrier_; }

 private:
  VecX lower_, upper_;
  Barrier barrier_;
};

}  // namespace pliant
