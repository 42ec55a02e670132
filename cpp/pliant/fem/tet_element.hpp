#pragma once
/// @file
/// Linear tetrahedron kinematics: F = Ds Dm^-1 and the constant map dvec(F)/dx (9 x 12).

#include <pliant/common/types.hpp>

#include <Eigen/LU>

namespace pliant {

using Mat12 = Eigen::Matrix<double, 12, 12>;
using Vec12 = Eigen::Matrix<double, 12, 1>;
using Mat9x12 = Eigen::Matrix<double, 9, 12>;

/// Rest-state data of one element, computed once.
struct TetRestShape {
  Mat3 Dm_inv;                        ///< inverse of [X1-X0, X2-X0, X3-X0]
  Eigen::Matrix<double, 4, 3> grad;   ///< rows: gradients of the 4 shape functions (1/m)
  double volume = 0.0;                ///< rest volume (m^3)

  TetRestShape() = default;
  TetRestShape(const Vec3& X0, const Vec3& X1, const Vec3& X2, const Vec3& X3) {
    Mat3 Dm;
    Dm.col(0) = X1 - X0;
    Dm.col(1) = X2 - X0;
    Dm.col(2) = X3 - X0;
    volume = Dm.determinant() / 6.0;
    Dm_inv = Dm.inverse();
    grad.block<3, 3>(1, 0) = Dm_inv;
    grad.row(0) = -Dm_inv.colwise().sum();
  }

  /// Deformation gradient from the 4 current node positions.
  Mat3 deformation_gradient(const Vec3& x0, const Vec3& x1, const Vec3& x2, const Vec3& x3) const {
    Mat3 Ds;
    Ds.col(0) = x1 - x0;
    Ds.col(1) = x2 - x0;
    Ds.col(2) = x3 - x0;
    return Ds * Dm_inv;
  }

  /// dvec(F)/dx for x = [x0; x1; x2; x3]: F_ij = sum_a x_a,i grad(a, j).
  Mat9x12 dF_dx() const {
    Mat9x12 D = Mat9x12::Zero();
    for (int a = 0; a < 4; ++a)
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) D(i + 3 * j, 3 * a + i) = grad(a, j);
    return D;
  }
};

}  // namespace pliant
