#pragma once
/// @file
/// The one-sided C^2 barrier used for joint limits and collisions (DESIGN.md section 4).

#include <algorithm>

namespace pliant {

/// Soft barrier on a constraint g >= 0. It is zero while g >= activation (the constraint holds
/// with that margin) and grows with the violation v = activation - g:
///   b = 0                                  for v <= 0
///   b = k v^3 / (6 eps)                    for 0 < v < eps   (smooth start)
///   b = k (v^2 / 2 - eps v / 2 + eps^2/6)  for v >= eps      (quadratic, C^2 at v = eps)
/// so b, b' and b'' are continuous; b'' = k on the quadratic part.
struct Barrier {
  double stiffness = 1.0;   ///< k (objective units per unit of g squared)
  double activation = 0.0;  ///< margin at which the barrier starts (units of g)
  double smoothing = 0.01;  ///< eps > 0 (units of g)

  /// b(g), db/dg and d2b/dg2 (the derivatives are in g, not v).
  double value(double g) const {
    const double v = activation - g;
    if (v <= 0) return 0.0;
    if (v < smoothing) return stiffness * v * v * v / (6.0 * smoothing);
    return stiffness * (0.5 * v * v - 0.5 * smoothing * v + smoothing * smoothing / 6.0);
  }
  double derivative(double g) const {
    const double v = activation - g;
    if (v <= 0) return 0.0;
    if (v < smoothing) return -stiffness * v * v / (2.0 * smoothing);
    return -stiffness * (v - 0.5 * smoothing);
  }
  double second_derivative(double g) const {
    const double v = activation - g;
    if (v <= 0) return 0.0;
    if (v < smoothing) return stiffness * v / smoothing;
    return stiffness;
  }
};

}  // namespace pliant
