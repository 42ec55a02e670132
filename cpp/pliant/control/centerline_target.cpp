#include "centerline_target.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>

namespace pliant {

CenterlineTarget::CenterlineTarget(const TetMesh& mesh, const Vec3& axis, int num_stations, double weight) {
  set_weight(weight);
  if (num_stations < 2) throw_invalid("CenterlineTarget: need at least 2 stations, got ", num_stations);
  if (!(axis.norm() > 0) || !axis.allFinite()) throw_invalid("CenterlineTarget: axis must be a non-zero vector");
  const Vec3 a = axis.normalized();
  const auto& X = mesh.rest_positions();
  const VecX s = X * a;
  const double lo = s.minCoeff(), hi = s.maxCoeff();
  spacing_ = (hi - lo) / (num_stations - 1);
  weights_.resize(static_cast<size_t>(num_stations));
  rest_centers_.resize(num_stations, 3);
  for (int k = 0; k < num_stations; ++k) {
    const double sk = lo + k * spacing_;
    double total = 0.0;
    auto& w = weights_[static_cast<size_t>(k)];
    for (Index i = 0; i < X.rows(); ++i) {
      const double h = 1.0 - std::abs(s[i] - sk) / spacing_;
      if (h > 1e-9) {
        w.emplace_back(i, h);
        total += h;
      }
    }
    if (w.empty()) throw_invalid("CenterlineTarget: no node near station ", k);
    for (auto& p : w) p.second /= total;
    Vec3 c = Vec3::Zero();
    for (const auto& [i, wi] : w) c += wi * X.row(i).transpose();
    rest_centers_.row(k) = c.transpose();
  }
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
  const double mid_station = 0.5 * (num_stations() - 1);
  MatX3 t(num_stations(), 3);
  for (int k = 0; k < num_stations(); ++k) {
    const double u = 0.5 * total + (k - mid_station) * spacing_;  // arc length of sample k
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
