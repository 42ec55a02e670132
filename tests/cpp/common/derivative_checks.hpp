#pragma once
// Finite-difference checks shared by every derivative test: one pair of central-difference
// kernels (of a scalar function and of a vector function), used for the energies' gradients and
// Hessians and for the control objective terms' gradients in x and theta, their theta-Hessians
// and their residual Jacobians.

#include <pliant/control/objective.hpp>
#include <pliant/energies/energy.hpp>
#include <pliant/linalg/block_assembler.hpp>

#include <gtest/gtest.h>

#include <Eigen/SparseCore>
#include <algorithm>
#include <random>
#include <vector>

namespace pliant::testing {

/// Central differences of a scalar function f at x, step h: (f(x + h e_i) - f(x - h e_i)) / 2h.
template <class Scalar>
VecX fd_gradient(const Scalar& f, const VecX& x, double h) {
  VecX fd(x.size());
  VecX xp = x, xm = x;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    fd[i] = (f(xp) - f(xm)) / (2 * h);
    xp[i] = xm[i] = x[i];
  }
  return fd;
}

/// Central differences of a vector function g at x, step h: column i is dg/dx_i.
template <class Vector>
MatX fd_jacobian(const Vector& g, const VecX& x, double h) {
  VecX xp = x, xm = x;
  MatX fd;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    const VecX d = (g(xp) - g(xm)) / (2 * h);
    if (i == 0) fd.resize(d.size(), x.size());
    fd.col(i) = d;
    xp[i] = xm[i] = x[i];
  }
  return fd;
}

/// Full symmetric dense matrix from an upper-triangular sparse one.
inline MatX dense_symmetric(const SparseMatrix& upper) {
  MatX U = MatX(upper);
  MatX full = U + U.transpose();
  full.diagonal() = U.diagonal();
  return full;
}

/// Random perturbation of the rest state: x = X + amplitude * uniform(-1, 1).
inline VecX perturbed(const VecX& X, double amplitude, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  VecX x = X;
  for (Eigen::Index i = 0; i < x.size(); ++i) x[i] += amplitude * u(rng);
  return x;
}

/// Relative error |a - b| / max(|b|, floor).
inline double relative_error(const MatX& a, const MatX& b, double floor = 1e-12) {
  return (a - b).norm() / std::max(b.norm(), floor);
}

inline VecX energy_gradient(const Energy& E, const VecX& x) {
  VecX g = VecX::Zero(x.size());
  E.add_gradient(x, g);
  return g;
}

/// Gradient check with step h; returns the relative error.
inline double gradient_fd_error(const Energy& E, const VecX& x, double h) {
  return relative_error(energy_gradient(E, x), fd_gradient([&](const VecX& y) { return E.value(y); }, x, h));
}

/// Hessian check (assembled through the real pattern) with step h; returns the relative error.
inline double hessian_fd_error(Energy& E, const VecX& x, double h, bool project = false) {
  BlockAssembler H(x.size() / 3);
  E.declare_pattern(H);
  H.finalize();
  E.bind(H);
  H.set_zero();
  E.add_hessian(x, H, project);
  const MatX A = dense_symmetric(H.matrix());
  return relative_error(A, fd_jacobian([&](const VecX& y) { return energy_gradient(E, y); }, x, h));
}

// --- control objective terms O(x, theta) ------------------------------------------------------

/// dO/dx of a term (size of x).
inline VecX term_x_gradient(const ObjectiveTerm& t, const VecX& x, const VecX& theta) {
  VecX gx = VecX::Zero(x.size()), gt = VecX::Zero(theta.size());
  t.add_gradient(x, theta, gx, gt);
  return gx;
}

/// dO/dtheta of a term (size of theta).
inline VecX term_theta_gradient(const ObjectiveTerm& t, const VecX& x, const VecX& theta) {
  VecX gx = VecX::Zero(x.size()), gt = VecX::Zero(theta.size());
  t.add_gradient(x, theta, gx, gt);
  return gt;
}

/// The term's theta-Hessian (its add_theta_hessian into a zero matrix).
inline MatX term_theta_hessian(const ObjectiveTerm& t, const VecX& theta) {
  MatX H = MatX::Zero(theta.size(), theta.size());
  t.add_theta_hessian(theta, H);
  return H;
}

/// A term's gradients against central differences of its value, every component, at a point
/// where the term is active: the value and the analytic gradient being checked must not vanish
/// there (a check of 0 against 0 proves nothing), in x when the term depends on x.
inline void expect_term_gradient_matches_fd(const ObjectiveTerm& t, const VecX& x, const VecX& theta, double h,
                                            double tolerance) {
  SCOPED_TRACE(t.name());
  ASSERT_NE(t.value(x, theta), 0.0) << "not active here";
  const VecX gx = term_x_gradient(t, x, theta), gt = term_theta_gradient(t, x, theta);
  ASSERT_GT(gx.norm() + gt.norm(), 0.0) << "zero gradient: not active here";
  if (t.depends_on_x()) {
    ASSERT_GT(gx.norm(), 0.0) << "x-gradient zero: not active in x here";
  }
  const VecX fd_x = fd_gradient([&](const VecX& y) { return t.value(y, theta); }, x, h);
  const VecX fd_t = fd_gradient([&](const VecX& q) { return t.value(x, q); }, theta, h);
  EXPECT_LT(relative_error(gx, fd_x, 1e-9), tolerance) << "x-gradient\n" << gx.transpose() << "\nfd\n" << fd_x.transpose();
  EXPECT_LT(relative_error(gt, fd_t, 1e-9), tolerance) << "theta-gradient\n" << gt.transpose() << "\nfd\n" << fd_t.transpose();
}

/// A least-squares term: O = 1/2 |r|^2, and J = dr/dx S + dr/dtheta against central
/// differences of r along x(theta) = x + S (theta - theta_at), for any S (a random dx/dtheta).
inline void expect_residuals_match(const ObjectiveTerm& t, const VecX& x, const VecX& theta, const MatX& S, double h,
                                   double tolerance) {
  SCOPED_TRACE(t.name());
  ASSERT_GT(t.num_residuals(), 0);
  auto r = [&](const VecX& q) {
    VecX out(t.num_residuals());
    t.residuals(x + S * (q - theta), q, out);
    return out;
  };
  const VecX r0 = r(theta);
  EXPECT_NEAR(0.5 * r0.squaredNorm(), t.value(x, theta), 1e-12 * std::max(1.0, t.value(x, theta)));
  MatX J(t.num_residuals(), theta.size());
  t.residual_jacobian(x, theta, S, J);
  ASSERT_GT(J.norm(), 0.0);
  const MatX fd = fd_jacobian(r, theta, h);
  EXPECT_LT(relative_error(J, fd), tolerance) << "J\n" << J << "\nfd\n" << fd;
}

}  // namespace pliant::testing
