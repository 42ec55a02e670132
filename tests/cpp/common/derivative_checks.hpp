#pragma once
// Finite-difference checks shared by every energy test: the gradient against central
// differences of the value, the Hessian against central differences of the gradient.

#include <pliant/energies/energy.hpp>
#include <pliant/linalg/block_assembler.hpp>

#include <gtest/gtest.h>

#include <Eigen/SparseCore>
#include <random>

namespace pliant::testing {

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
  const VecX g = energy_gradient(E, x);
  VecX fd(x.size());
  VecX xp = x, xm = x;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    fd[i] = (E.value(xp) - E.value(xm)) / (2 * h);
    xp[i] = xm[i] = x[i];
  }
  return relative_error(g, fd);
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
  MatX fd(x.size(), x.size());
  VecX xp = x, xm = x;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    xp[i] = x[i] + h;
    xm[i] = x[i] - h;
    fd.col(i) = (energy_gradient(E, xp) - energy_gradient(E, xm)) / (2 * h);
    xp[i] = xm[i] = x[i];
  }
  return relative_error(A, fd);
}

}  // namespace pliant::testing
