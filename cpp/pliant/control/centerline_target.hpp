#pragma once
/// @file
/// Centre-line target for bars and ropes: centre points c_k(x) = sum_j W_kj x_j of cross-sections
/// at stations along the rest axis, pulled toward a user curve resampled by arc length:
/// O = w/2 sum_k |c_k(x) - gamma_k|^2.

#include <pliant/control/objective.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <vector>

namespace pliant {

class CenterlineTarget final : public ObjectiveTerm {
 public:
  /// Stations at num_stations equally spaced positions s_k along `axis` (a direction through
  /// the origin) between the mesh's extreme rest projections; the end stations cut just inside
  /// the ends. Each centre is the area centroid of the rest mesh's cross-section by the plane
  /// X . axis = s_k, its corners interpolated along the tet edges they lie on: a fixed linear
  /// combination of node positions, so it works for any tet mesh of a bar (layered or not) and
  /// follows the material through the deformation. @throws std::invalid_argument for < 2
  /// stations, a zero axis, or a station plane that cuts no cross-section (a pointed end).
  CenterlineTarget(const TetMesh& mesh, const Vec3& axis, int num_stations, double weight = 1.0);

  std::string name() const override { return "centerline_target"; }
  bool depends_on_x() const override { return true; }
  double value(const VecX& x, const VecX& theta) const override;
  void add_gradient(const VecX& x, const VecX& theta, VecX& gx, VecX& gtheta) const override;
  Index num_residuals() const override { return has_curve_ ? 3 * num_stations() : 0; }
  void residuals(const VecX& x, const VecX& theta, Eigen::Ref<VecX> r) const override;
  void residual_jacobian(const VecX& x, const VecX& theta, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const override;
  void target_distances(const VecX& x, std::vector<double>& out) const override;

  /// Set the target curve: a polyline of p >= 2 points (p x 3, m). It is resampled by arc length
  /// at the stations' rest spacing, the curve's arc-length midpoint matching the middle station,
  /// station 0 toward the curve's first point; beyond a curve end the samples continue along the
  /// end segment's direction. @throws std::invalid_argument for non-finite or coincident points.
  void set_curve(ConstRef<MatX3> points);
  /// Set the station targets directly (num_stations x 3).
  void set_station_targets(ConstRef<MatX3> targets);
  void clear() { has_curve_ = false; }
  bool has_curve() const { return has_curve_; }

  int num_stations() const { return static_cast<int>(weights_.size()); }
  /// Station spacing along the axis (m).
  double spacing() const { return spacing_; }
  /// Arc length of each rest centre along the rest centre-line polyline, from station 0 (m).
  const VecX& rest_arc_lengths() const { return rest_arc_lengths_; }
  /// Centre points c_k(x) (num_stations x 3).
  MatX3 centers(const VecX& x) const;
  /// Rest centre points.
  const MatX3& rest_centers() const { return rest_centers_; }
  const MatX3& station_targets() const { return targets_; }

 private:
  Vec3 center(const VecX& x, int k) const;
  std::vector<std::vector<std::pair<Index, double>>> weights_;  // per station: (node, weight)
  MatX3 rest_centers_;
  VecX rest_arc_lengths_;
  MatX3 targets_;
  double spacing_ = 0.0;
  bool has_curve_ = false;
};

}  // namespace pliant
