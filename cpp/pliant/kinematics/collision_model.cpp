#include "collision_model.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/text_file.hpp>

#include <cmath>
#include <numeric>
#include <set>
#include <sstream>

namespace pliant {

CollisionModel::CollisionModel(const RobotModel& model, std::vector<CollisionSphere> spheres,
                               const std::vector<std::pair<int, int>>& ignored_link_pairs)
    : spheres_(std::move(spheres)), nq_(model.nq()) {
  for (size_t s = 0; s < spheres_.size(); ++s) {
    const auto& sp = spheres_[s];
    if (sp.link < 0 || sp.link >= model.num_links())
      throw_invalid("CollisionModel: sphere ", s, " has link index ", sp.link, " outside [0, ", model.num_links(), ")");
    if (!(sp.radius > 0.0) || !std::isfinite(sp.radius) || !sp.center.allFinite())
      throw_invalid("CollisionModel: sphere ", s, " needs a finite centre and a positive radius");
  }
  // rigid bodies: a link joined to its parent by a fixed joint belongs to the parent's body
  body_of_link_.assign(static_cast<size_t>(model.num_links()), 0);
  std::iota(body_of_link_.begin(), body_of_link_.end(), 0);
  for (const Joint& j : model.joints())  // topological order: the parent's body is final
    if (j.type == JointType::FIXED) body_of_link_[static_cast<size_t>(j.child_link)] = body_of_link_[static_cast<size_t>(j.parent_link)];
  std::set<std::pair<int, int>> excluded;  // body pairs (min, max)
  auto key = [](int a, int b) { return std::make_pair(std::min(a, b), std::max(a, b)); };
  for (const Joint& j : model.joints())
    if (j.type != JointType::FIXED)
      excluded.insert(key(body_of_link_[static_cast<size_t>(j.parent_link)], body_of_link_[static_cast<size_t>(j.child_link)]));
  for (const auto& [a, b] : ignored_link_pairs) {
    if (a < 0 || b < 0 || a >= model.num_links() || b >= model.num_links())
      throw_invalid("CollisionModel: ignored link pair (", a, ", ", b, ") outside [0, ", model.num_links(), ")");
    excluded.insert(key(body_of_link_[static_cast<size_t>(a)], body_of_link_[static_cast<size_t>(b)]));
  }
  for (size_t i = 0; i < spheres_.size(); ++i)
    for (size_t j = i + 1; j < spheres_.size(); ++j) {
      const int bi = body_of_link_[static_cast<size_t>(spheres_[i].link)];
      const int bj = body_of_link_[static_cast<size_t>(spheres_[j].link)];
      if (bi == bj || excluded.count(key(bi, bj))) continue;
      pairs_.emplace_back(static_cast<int>(i), static_cast<int>(j));
    }
}

CollisionModel CollisionModel::from_string(const RobotModel& model, const std::string& text, const std::string& source) {
  std::istringstream in(text);
  std::string line;
  int row = 0;
  std::vector<CollisionSphere> spheres;
  std::vector<std::pair<int, int>> ignored;
  auto link_of = [&](const std::string& name) {
    try {
      return model.link_index(name);
    } catch (const std::out_of_range&) {
      throw_invalid(source, ":", row, ": unknown link '", name, "' for robot '", model.name(), "'");
    }
  };
  while (std::getline(in, line)) {
    ++row;
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream words(line);
    std::string kind;
    if (!(words >> kind)) continue;
    if (kind == "sphere") {
      std::string link;
      CollisionSphere s;
      if (!(words >> link >> s.center.x() >> s.center.y() >> s.center.z() >> s.radius))
        throw_invalid(source, ":", row, ": expected 'sphere <link> <x> <y> <z> <radius>'");
      std::string extra;
      if (words >> extra) throw_invalid(source, ":", row, ": unexpected '", extra, "' after the radius");
      if (!(s.radius > 0.0) || !std::isfinite(s.radius) || !s.center.allFinite())
        throw_invalid(source, ":", row, ": sphere needs a finite centre and a positive radius");
      s.link = link_of(link);
      spheres.push_back(s);
    } else if (kind == "ignore") {
      std::string a, b, extra;
      if (!(words >> a >> b) || (words >> extra)) throw_invalid(source, ":", row, ": expected 'ignore <link_a> <link_b>'");
      ignored.emplace_back(link_of(a), link_of(b));
    } else {
      throw_invalid(source, ":", row, ": unknown entry '", kind, "' (expected 'sphere' or 'ignore')");
    }
  }
  if (spheres.empty()) throw_invalid(source, ": no spheres");
  return CollisionModel(model, std::move(spheres), ignored);
}

CollisionModel CollisionModel::from_file(const RobotModel& model, const std::string& path) {
  return from_string(model, read_text_file(path, "collision sphere file"), path);
}

void CollisionModel::centers(const RobotData& data, Eigen::Ref<MatX3> out) const {
  PLIANT_CHECK_SIZE(out.rows(), num_spheres(), "CollisionModel.centers: rows of out");
  for (size_t s = 0; s < spheres_.size(); ++s)
    out.row(static_cast<Eigen::Index>(s)) = point_position(data, spheres_[s].link, spheres_[s].center).transpose();
}

void CollisionModel::distances(const RobotData& data, Eigen::Ref<VecX> out) const {
  PLIANT_CHECK_SIZE(out.size(), num_pairs(), "CollisionModel.distances: size of out");
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const auto& a = spheres_[static_cast<size_t>(pairs_[k].first)];
    const auto& b = spheres_[static_cast<size_t>(pairs_[k].second)];
    out[static_cast<Eigen::Index>(k)] =
        (point_position(data, a.link, a.center) - point_position(data, b.link, b.center)).norm() - a.radius - b.radius;
  }
}

void CollisionModel::distance_jacobian(const RobotModel& model, const RobotData& data, Eigen::Ref<MatX> out) const {
  PLIANT_CHECK_SIZE(out.rows(), num_pairs(), "CollisionModel.distance_jacobian: rows of out");
  PLIANT_CHECK_SIZE(out.cols(), nq_, "CollisionModel.distance_jacobian: columns of out");
  Mat3X Ja(3, nq_), Jb(3, nq_);
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const auto& a = spheres_[static_cast<size_t>(pairs_[k].first)];
    const auto& b = spheres_[static_cast<size_t>(pairs_[k].second)];
    const Vec3 d = point_position(data, a.link, a.center) - point_position(data, b.link, b.center);
    const double len = d.norm();
    // coincident centres have no direction; any unit vector is a valid subgradient
    const Vec3 n = len > 1e-12 ? Vec3(d / len) : Vec3::UnitZ();
    point_jacobian(model, data, a.link, a.center, Ja);
    point_jacobian(model, data, b.link, b.center, Jb);
    out.row(static_cast<Eigen::Index>(k)) = n.transpose() * (Ja - Jb);
  }
}

std::vector<int> CollisionModel::pairs_within(const RobotData& data, double margin) const {
  std::vector<int> out;
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const auto& a = spheres_[static_cast<size_t>(pairs_[k].first)];
    const auto& b = spheres_[static_cast<size_t>(pairs_[k].second)];
    const double dist =
        (point_position(data, a.link, a.center) - point_position(data, b.link, b.center)).norm() - a.radius - b.radius;
    if (dist < margin) out.push_back(static_cast<int>(k));
  }
  return out;
}

}  // namespace pliant
