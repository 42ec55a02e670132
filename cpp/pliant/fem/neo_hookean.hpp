#pragma once
/// @file
/// Compressible neo-Hookean energy density and its derivatives in the deformation gradient:
///   Psi(F) = mu/2 (tr(F^T F) - 3) - mu ln J + lambda/2 (ln J)^2,  J = det F.
/// Matrices are vectorised column-major: vec(F)[i + 3 j] = F(i, j).

#include <pliant/common/types.hpp>

namespace pliant {

using Mat9 = Eigen::Matrix<double, 9, 9>;

/// Energy density (J/m^3); +infinity when J <= 0 (an inverted element has no finite energy).
double neo_hookean_density(const Mat3& F, double mu, double lambda);
/// The same from ln J already computed (element loops take J, ln J and F^-T once per element).
double neo_hookean_density(const Mat3& F, double ln_J, double mu, double lambda);

/// First Piola-Kirchhoff stress P = dPsi/dF = mu (F - F^-T) + lambda ln J F^-T (Pa). @pre det F > 0.
Mat3 neo_hookean_stress(const Mat3& F, double mu, double lambda);
/// The same from F^-T and ln J already computed.
Mat3 neo_hookean_stress(const Mat3& F, const Mat3& F_inv_T, double ln_J, double mu, double lambda);

/// dvec(P)/dvec(F), 9 x 9 and symmetric. @pre det F > 0.
Mat9 neo_hookean_stress_derivative(const Mat3& F, double mu, double lambda);

/// Replace a symmetric matrix by its projection onto the positive semi-definite cone
/// (negative eigenvalues clamped to zero).
Mat9 project_psd(const Mat9& A);

}  // namespace pliant
