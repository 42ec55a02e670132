#include "neo_hookean.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include <cmath>
#include <limits>

namespace pliant {

double neo_hookean_density(const Mat3& F, double mu, double lambda) {
  const double J = F.determinant();
  if (!(J > 0.0)) return std::numeric_limits<double>::infinity();
  return neo_hookean_density(F, std::log(J), mu, lambda);
}

double neo_hookean_density(const Mat3& F, double ln_J, double mu, double lambda) {
  return 0.5 * mu * (F.squaredNorm() - 3.0) - mu * ln_J + 0.5 * lambda * ln_J * ln_J;
}

Mat3 neo_hookean_stress(const Mat3& F, double mu, double lambda) {
  return neo_hookean_stress(F, F.inverse().transpose(), std::log(F.determinant()), mu, lambda);
}

Mat3 neo_hookean_stress(const Mat3& F, const Mat3& F_inv_T, double ln_J, double mu, double lambda) {
  return mu * (F - F_inv_T) + lambda * ln_J * F_inv_T;
}

Mat9 neo_hookean_stress_derivative(const Mat3& F, double mu, double lambda) {
  // dP_ij/dF_kl = mu d_ik d_jl + (mu - lambda ln J) G_il G_kj + lambda G_ij G_kl,  G = F^-T
  const double J = F.determinant();
  const Mat3 G = F.inverse().transpose();
  const double c = mu - lambda * std::log(J);
  Mat9 D;
  for (int l = 0; l < 3; ++l)
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i)
          D(i + 3 * j, k + 3 * l) = c * G(i, l) * G(k, j) + lambda * G(i, j) * G(k, l);
  D.diagonal().array() += mu;
  return D;
}

Mat9 project_psd(const Mat9& A) {
  Eigen::SelfAdjointEigenSolver<Mat9> eig(A);
  const auto& lam = eig.eigenvalues();
  if (lam.minCoeff() >= 0.0) return A;
  const auto& Q = eig.eigenvectors();
  return Q * lam.cwiseMax(0.0).asDiagonal() * Q.transpose();
}

}  // namespace pliant
