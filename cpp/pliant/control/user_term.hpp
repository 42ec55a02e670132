#pragma once
/// @file
/// Base for objective terms written outside C++ (Python): value and gradients returned by value.

#include <pliant/common/errors.hpp>
#include <pliant/control/objective.hpp>

#include <utility>

namespace pliant {

/// A term defined by value(x, theta) and gradient(x, theta) -> (dO/dx, dO/dtheta); the Python
/// bindings let Python classes derive from it. The weight multiplies both.
class UserTerm : public ObjectiveTerm {
 public:
  /// @param[in] name for reports. @param[in] depends_on_x false for terms of theta only (then
  /// no adjoint solve is spent on them).
  explicit UserTerm(std::string name = "user_term", bool depends_on_x = true)
      : name_(std::move(name)), depends_on_x_(depends_on_x) {}
  std::string name() const override { return name_; }
  bool depends_on_x() const override { return depends_on_x_; }
  /// Unweighted (dO/dx of size 3n, dO/dtheta of size nq).
  virtual std::pair<VecX, VecX> gradient(const VecX& x, const VecX& theta) const = 0;
  /// Unweighted value.
  virtual double raw_value(const VecX& x, const VecX& theta) const = 0;

  double value(const VecX& x, const VecX& theta) const final { return weight_ * raw_value(x, theta); }
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const final {
    const auto [dx, dt] = gradient(x, theta);
    PLIANT_CHECK_SIZE(dx.size(), x.size(), name() + ".gradient: size of dO/dx");
    PLIANT_CHECK_SIZE(dt.size(), theta.size(), name() + ".gradient: size of dO/dtheta");
    gx += weight_ * dx;
    gtheta += weight_ * dt;
  }

 private:
  std::string name_;
  bool depends_on_x_;
};

}  // namespace pliant
