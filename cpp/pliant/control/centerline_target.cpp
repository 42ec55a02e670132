#include "centerline_target.hpp"

#include <pliant/common/errors.hpp>

#include <array>
#include <cmath>
#include <map>

namespace pliant {

namespace {

// a section polygon's corner: the point (1 - t) X_i + t X_j where the plane crosses edge (i, j)
struct Corner {
  Index i, j;
  double t;
};

// The cross-section of a tet mesh by the plane {X : X . a = s} (along[i] = X_i . a), as an
// area-weighted centroid: each tet the plane cuts contributes its section polygon (a triangle or
// a quad whose corners lie on tet edges), the polygon's rest area weighting its centroid.
// Corners are interpolated along their edges, so the centroid is a fixed linear combination of
// node positions (the weights returned, summing to 1), exactly the rest section's centroid at
// rest and carried by the deformation like material points are. Nodes within `tolerance` of the plane count as below
// it when zero_below, else above (the plane is taken infinitesimally to the other side of them),
// so a plane through a node layer or through an end face cuts a well-defined section.
std::vector<std::pair<Index, double>> section_weights(const TetMesh& mesh, const VecX& along, double s, double tolerance,
                                                      bool zero_below, double& area) {
  const MatX3& X = mesh.rest_positions();
  std::map<Index, double> weights;
  area = 0.0;
  for (Index e = 0; e < mesh.num_tets(); ++e) {
    std::array<Index, 4> below{}, above{};
    std::array<double, 4> d_below{}, d_above{};
    int nb = 0, na = 0;
    for (int c = 0; c < 4; ++c) {
      const Index i = mesh.tets()(e, c);
      double d = along[i] - s;
      if (std::abs(d) <= tolerance) d = 0.0;
      if (d < 0.0 || (d == 0.0 && zero_below)) {
        below[static_cast<size_t>(nb)] = i;
        d_below[static_cast<size_t>(nb++)] = d;
      } else {
        above[static_cast<size_t>(na)] = i;
        d_above[static_cast<size_t>(na++)] = d;
      }
    }
    if (nb == 0 || na == 0) continue;
    auto corner = [&](int b, int c) {
      const double db = d_below[static_cast<size_t>(b)], dc = d_above[static_cast<size_t>(c)];
      return Corner{below[static_cast<size_t>(b)], above[static_cast<size_t>(c)], db / (db - dc)};
    };
    std::vector<Corner> polygon;
    if (nb == 1)
      polygon = {corner(0, 0), corner(0, 1), corner(0, 2)};
    else if (na == 1)
      polygon = {corner(0, 0), corner(1, 0), corner(2, 0)};
    else  // two and two: the quad goes round the four crossed edges
      polygon = {corner(0, 0), corner(0, 1), corner(1, 1), corner(1, 0)};
    auto position = [&](const Corner& p) -> Vec3 {
      return (1.0 - p.t) * X.row(p.i).transpose() + p.t * X.row(p.j).transpose();
    };
    for (size_t f = 1; f + 1 < polygon.size(); ++f) {  // fan triangles of the convex polygon
      const std::array<Corner, 3> tri{polygon[0], polygon[f], polygon[f + 1]};
      const double a = 0.5 * (position(tri[1]) - position(tri[0])).cross(position(tri[2]) - position(tri[0])).norm();
      area += a;
      for (const Corner& p : tri) {
        weights[p.i] += a / 3.0 * (1.0 - p.t);
        weights[p.j] += a / 3.0 * p.t;
      }
    }
  }
  std::vector<std::pair<Index, double>> out;
  if (!(area > 0.0)) return out;
  for (const auto& [i, w] : weights)
    if (w > 0.0) out.emplace_back(i, w / area);
  return out;
}

}  // namespace

CenterlineTarget::CenterlineTarget(const TetMesh& mesh, const Vec3& axis, int num_stations, double weight) {
  set_weight(weight);
  if (num_stations < 2) throw_invalid("CenterlineTarget: need at least 2 stations, got ", num_stations);
  if (!(axis.norm() > 0) || !axis.allFinite()) throw_invalid("CenterlineTarget: axis must be a non-zero vector");
  const Vec3 a = axis.normalized();
  const auto& X = mesh.rest_positions();
  const VecX along = X * a;
  const double lo = along.minCoeff(), hi = along.maxCoeff();
  if (!(hi > lo)) throw_invalid("CenterlineTarget: the mesh has no extent along the axis");
  spacing_ = (hi - lo) / (num_stations - 1);
  // nodes this close to a station's plane count as on it (rounding of layered meshes)
  const double tolerance = 1e-9 * (hi - lo);
  weights_.resize(static_cast<size_t>(num_stations));
  rest_centers_.resize(num_stations, 3);
  for (int k = 0; k < num_stations; ++k) {
    // the end stations cut the bar just inside its ends; the others either side of their plane
    const bool zero_below = 2 * k < num_stations - 1;
    double area = 0.0;
    weights_[static_cast<size_t>(k)] = section_weights(mesh, along, lo + k * spacing_, tolerance, zero_below, area);
    if (weights_[static_cast<size_t>(k)].empty())
      throw_invalid("CenterlineTarget: the plane of station ", k, " (", lo + k * spacing_,
                    " m along the axis) cuts the mesh in no cross-section of positive area");
    Vec3 c = Vec3::Zero();
    for (const auto& [i, wi] : weights_[static_cast<size_t>(k)]) c += wi * X.row(i).transpose();
    rest_centers_.row(k) = c.transpose();
  }
  rest_arc_lengths_.resize(num_stations);
  rest_arc_lengths_[0] = 0.0;
  for (int k = 1; k < num_stations; ++k)
    rest_arc_lengths_[k] = rest_arc_lengths_[k - 1] + (rest_centers_.row(k) - rest_centers_.row(k - 1)).norm();
  targets_ = rest_centers_;
}

Vec3 CenterlineTarget::center(const VecX& x, int k) const {
  Vec3 c = Vec3::Zero();
  for (const auto& [i, w] : weights_[static_cast<size_t>(k)]) c += w * x.segment<3>(3 * i);
  return c;
}

MatX3 CenterlineTarget::centers(const VecX& x) const {
  MatX3 C(num_stations(), 3);
  for (int k = 0; k < num_stations(); ++k) C.row(k) = center(x, k).transpose();
  return C;
}

void CenterlineTarget::set_station_targets(ConstRef<MatX3> targets) {
  PLIANT_CHECK_SIZE(targets.rows(), num_stations(), "CenterlineTarget.set_station_targets: rows");
  if (!targets.allFinite()) throw_invalid("CenterlineTarget: station targets are not finite");
  targets_ = targets;
  has_curve_ = true;
}

void CenterlineTarget::set_curve(ConstRef<MatX3> points) {
  if (points.rows() < 2) throw_invalid("CenterlineTarget.set_curve: need at least 2 points, got ", points.rows());
  if (!points.allFinite()) throw_invalid("CenterlineTarget.set_curve: the curve has non-finite points");
  // cumulative arc length, dropping repeated points
  std::vector<Vec3> p{points.row(0).transpose()};
  std::vector<double> len{0.0};
  for (Index i = 1; i < points.rows(); ++i) {
    const Vec3 q = points.row(i).transpose();
    const double d = (q - p.back()).norm();
    if (d > 1e-12) {
      p.push_back(q);
      len.push_back(len.back() + d);
    }
  }
  if (p.size() < 2) throw_invalid("CenterlineTarget.set_curve: all curve points coincide");
  const double total = len.back();
  const double rest_middle = 0.5 * rest_arc_lengths_[num_stations() - 1];
  MatX3 t(num_stations(), 3);
  for (int k = 0; k < num_stations(); ++k) {
    const double u = 0.5 * total + (rest_arc_lengths_[k] - rest_middle);  // arc length of sample k
    size_t seg;
    if (u <= 0.0)
      seg = 0;
    else if (u >= total)
      seg = p.size() - 2;
    else {
      seg = 0;
      while (len[seg + 1] < u) ++seg;
    }
    const double f = (u - len[seg]) / (len[seg + 1] - len[seg]);
    t.row(k) = (p[seg] + f * (p[seg + 1] - p[seg])).transpose();
  }
  targets_ = t;
  has_curve_ = true;
}

double CenterlineTarget::value(const VecX& x, const VecX&) const {
  if (!has_curve_) return 0.0;
  double v = 0.0;
  for (int k = 0; k < num_stations(); ++k) v += (center(x, k) - targets_.row(k).transpose()).squaredNorm();
  return 0.5 * weight_ * v;
}

void CenterlineTarget::add_gradient(const VecX& x, const VecX&, VecX& gx, VecX&) const {
  if (!has_curve_) return;
  for (int k = 0; k < num_stations(); ++k) {
    const Vec3 e = weight_ * (center(x, k) - targets_.row(k).transpose());
    for (const auto& [i, w] : weights_[static_cast<size_t>(k)]) gx.segment<3>(3 * i) += w * e;
  }
}

void CenterlineTarget::residuals(const VecX& x, const VecX&, Eigen::Ref<VecX> r) const {
  const double s = std::sqrt(weight_);
  for (int k = 0; k < num_stations(); ++k) r.segment<3>(3 * k) = s * (center(x, k) - targets_.row(k).transpose());
}

void CenterlineTarget::residual_jacobian(const VecX&, const VecX&, ConstRef<MatX> dx_dtheta, Eigen::Ref<MatX> J) const {
  const double s = std::sqrt(weight_);
  J.setZero();
  for (int k = 0; k < num_stations(); ++k)
    for (const auto& [i, w] : weights_[static_cast<size_t>(k)]) J.middleRows<3>(3 * k) += (s * w) * dx_dtheta.middleRows<3>(3 * i);
}

void CenterlineTarget::target_distances(const VecX& x, std::vector<double>& out) const {
  if (!has_curve_) return;
  for (int k = 0; k < num_stations(); ++k) out.push_back((center(x, k) - targets_.row(k).transpose()).norm());
}

}  // namespace pliant
