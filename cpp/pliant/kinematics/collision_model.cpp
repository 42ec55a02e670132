#include "collision_model.hpp"

#include <pliant/common/errors.hpp>
#include <pliant/common/text_file.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>
#include <sstream>

namespace pliant {
namespace {

constexpr size_t kClusterSize = 16;

// splits the spheres at the median of their centres' widest extent until each part has at
// most kClusterSize: nearby spheres share a cluster
void split_cluster(const std::vector<CollisionSphere>& spheres, std::vector<int> members, std::vector<std::vector<int>>& out) {
  if (members.size() <= kClusterSize) {
    out.push_back(std::move(members));
    return;
  }
  Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
  for (int s : members) {
    lo = lo.cwiseMin(spheres[static_cast<size_t>(s)].center);
    hi = hi.cwiseMax(spheres[static_cast<size_t>(s)].center);
  }
  Eigen::Index axis = 0;
  (hi - lo).maxCoeff(&axis);
  const auto mid = members.begin() + static_cast<long>(members.size() / 2);
  std::nth_element(members.begin(), mid, members.end(), [&](int a, int b) {
    return spheres[static_cast<size_t>(a)].center[axis] < spheres[static_cast<size_t>(b)].center[axis];
  });
  split_cluster(spheres, std::vector<int>(members.begin(), mid), out);
  split_cluster(spheres, std::vector<int>(mid, members.end()), out);
}

}  // namespace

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
  std::set<std::pair<int, int>> excluded_bodies;  // (min, max)
  auto key = [](int a, int b) { return std::make_pair(std::min(a, b), std::max(a, b)); };
  for (const Joint& j : model.joints())
    if (j.type != JointType::FIXED)
      excluded_bodies.insert(key(body_of_link_[static_cast<size_t>(j.parent_link)], body_of_link_[static_cast<size_t>(j.child_link)]));
  std::set<std::pair<int, int>> ignored_links;
  for (const auto& [a, b] : ignored_link_pairs) {
    if (a < 0 || b < 0 || a >= model.num_links() || b >= model.num_links())
      throw_invalid("CollisionModel: ignored link pair (", a, ", ", b, ") outside [0, ", model.num_links(), ")");
    ignored_links.insert(key(a, b));
  }
  // spheres by link, split into clusters of at most kClusterSize spheres, a bounding sphere
  // per cluster, and the pairs in blocks of two clusters: a large link (the robot's body) is
  // then skipped piece by piece, not only whole
  std::vector<std::vector<int>> by_link(static_cast<size_t>(model.num_links()));
  for (size_t s = 0; s < spheres_.size(); ++s) by_link[static_cast<size_t>(spheres_[s].link)].push_back(static_cast<int>(s));
  std::vector<std::vector<int>> bounds_of_link(by_link.size());
  for (size_t l = 0; l < by_link.size(); ++l) {
    std::vector<std::vector<int>> clusters;
    if (!by_link[l].empty()) split_cluster(spheres_, by_link[l], clusters);
    for (const auto& members : clusters) {
      Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
      for (int s : members) {
        lo = lo.cwiseMin(spheres_[static_cast<size_t>(s)].center);
        hi = hi.cwiseMax(spheres_[static_cast<size_t>(s)].center);
      }
      LinkBound b{static_cast<int>(l), 0.5 * (lo + hi), 0.0, members};
      for (int s : members)
        b.radius = std::max(b.radius, (spheres_[static_cast<size_t>(s)].center - b.center).norm() + spheres_[static_cast<size_t>(s)].radius);
      bounds_of_link[l].push_back(static_cast<int>(bounds_.size()));
      bounds_.push_back(b);
    }
    if (clusters.empty()) continue;
    // the link's clusters are consecutive: one sphere around them all, checked first
    LinkExtent e{static_cast<int>(l), Vec3::Zero(), 0.0, bounds_of_link[l].front(), bounds_of_link[l].back() + 1};
    Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
    for (int s : by_link[l]) {
      lo = lo.cwiseMin(spheres_[static_cast<size_t>(s)].center);
      hi = hi.cwiseMax(spheres_[static_cast<size_t>(s)].center);
    }
    e.center = 0.5 * (lo + hi);
    for (int s : by_link[l])
      e.radius = std::max(e.radius, (spheres_[static_cast<size_t>(s)].center - e.center).norm() + spheres_[static_cast<size_t>(s)].radius);
    extents_.push_back(e);
  }
  for (size_t la = 0; la < by_link.size(); ++la)
    for (size_t lb = la; lb < by_link.size(); ++lb) {
      if (by_link[la].empty() || by_link[lb].empty()) continue;
      const int ba = body_of_link_[la], bb = body_of_link_[lb];
      if (ba == bb || excluded_bodies.count(key(ba, bb)) || ignored_links.count(key(static_cast<int>(la), static_cast<int>(lb))))
        continue;
      for (int ca : bounds_of_link[la])
        for (int cb : bounds_of_link[lb]) {
          PairBlock block{ca, cb, static_cast<int>(pairs_.size()), 0};
          for (int i : bounds_[static_cast<size_t>(ca)].spheres)
            for (int j : bounds_[static_cast<size_t>(cb)].spheres) pairs_.emplace_back(std::min(i, j), std::max(i, j));
          block.end = static_cast<int>(pairs_.size());
          blocks_.push_back(block);
        }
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
  MatX3 c(num_spheres(), 3);
  centers(data, c);
  for (size_t k = 0; k < pairs_.size(); ++k) {
    const auto [i, j] = pairs_[k];
    out[static_cast<Index>(k)] = sphere_distance(c.row(i).transpose(), spheres_[static_cast<size_t>(i)].radius,
                                                 c.row(j).transpose(), spheres_[static_cast<size_t>(j)].radius)
                                     .distance;
  }
}

void CollisionModel::pair_gradient(const RobotModel& model, const RobotData& data, int pair, Eigen::Ref<VecX> out) const {
  if (pair < 0 || pair >= num_pairs()) throw_out_of_range("CollisionModel.pair_gradient: pair ", pair, " outside [0, ", num_pairs(), ")");
  PLIANT_CHECK_SIZE(out.size(), nq_, "CollisionModel.pair_gradient: size of out");
  const auto& a = spheres_[static_cast<size_t>(pairs_[static_cast<size_t>(pair)].first)];
  const auto& b = spheres_[static_cast<size_t>(pairs_[static_cast<size_t>(pair)].second)];
  const SphereDistance sd =
      sphere_distance(point_position(data, a.link, a.center), a.radius, point_position(data, b.link, b.center), b.radius);
  Mat3X Ja(3, nq_), Jb(3, nq_);
  point_jacobian(model, data, a.link, a.center, Ja);
  point_jacobian(model, data, b.link, b.center, Jb);
  out = (Ja - Jb).transpose() * sd.normal;
}

void CollisionModel::distance_jacobian(const RobotModel& model, const RobotData& data, Eigen::Ref<MatX> out) const {
  PLIANT_CHECK_SIZE(out.rows(), num_pairs(), "CollisionModel.distance_jacobian: rows of out");
  PLIANT_CHECK_SIZE(out.cols(), nq_, "CollisionModel.distance_jacobian: columns of out");
  VecX g(nq_);
  for (int k = 0; k < num_pairs(); ++k) {
    pair_gradient(model, data, k, g);
    out.row(k) = g.transpose();
  }
}

std::vector<SphereContact> CollisionModel::contacts_within(const RobotData& data, double margin) const {
  std::vector<Vec3> bound_centers(bounds_.size());
  for (size_t b = 0; b < bounds_.size(); ++b) bound_centers[b] = point_position(data, bounds_[b].link, bounds_[b].center);
  std::vector<Vec3> world(spheres_.size());
  std::vector<char> placed(spheres_.size(), 0);
  auto center = [&](int s) -> const Vec3& {
    if (!placed[static_cast<size_t>(s)]) {
      const auto& sp = spheres_[static_cast<size_t>(s)];
      world[static_cast<size_t>(s)] = point_position(data, sp.link, sp.center);
      placed[static_cast<size_t>(s)] = 1;
    }
    return world[static_cast<size_t>(s)];
  };
  std::vector<SphereContact> out;
  for (const PairBlock& block : blocks_) {
    const auto& ba = bounds_[static_cast<size_t>(block.bound_a)];
    const auto& bb = bounds_[static_cast<size_t>(block.bound_b)];
    if (sphere_distance(bound_centers[static_cast<size_t>(block.bound_a)], ba.radius,
                        bound_centers[static_cast<size_t>(block.bound_b)], bb.radius).distance >= margin)
      continue;  // no pair of the two links can be closer than their bounding spheres
    for (int k = block.begin; k < block.end; ++k) {
      const auto [i, j] = pairs_[static_cast<size_t>(k)];
      const SphereDistance sd =
          sphere_distance(center(i), spheres_[static_cast<size_t>(i)].radius, center(j), spheres_[static_cast<size_t>(j)].radius);
      if (sd.distance < margin) out.push_back({k, sd});
    }
  }
  return out;
}

std::vector<int> CollisionModel::pairs_within(const RobotData& data, double margin) const {
  std::vector<int> out;
  for (const SphereContact& c : contacts_within(data, margin)) out.push_back(c.pair);
  return out;
}

void CollisionModel::place(const RobotData& data, PlacedSpheres& out) const {
  out.centers.resize(spheres_.size());
  for (size_t s = 0; s < spheres_.size(); ++s) out.centers[s] = point_position(data, spheres_[s].link, spheres_[s].center);
  out.bound_centers.resize(bounds_.size());
  for (size_t b = 0; b < bounds_.size(); ++b) out.bound_centers[b] = point_position(data, bounds_[b].link, bounds_[b].center);
  out.extent_centers.resize(extents_.size());
  for (size_t e = 0; e < extents_.size(); ++e) out.extent_centers[e] = point_position(data, extents_[e].link, extents_[e].center);
}

void CollisionModel::spheres_near_point(const PlacedSpheres& placed, const Vec3& p, double margin,
                                        const std::vector<char>& skip_link, std::vector<PointContact>& out) const {
  for (size_t e = 0; e < extents_.size(); ++e) {
    if (!skip_link.empty() && skip_link[static_cast<size_t>(extents_[e].link)]) continue;
    spheres_of_extent_near_point(placed, e, p, margin, out);
  }
}

void CollisionModel::links_near_box(const PlacedSpheres& placed, const Vec3& lo, const Vec3& hi, double margin,
                                    const std::vector<char>& skip_link, std::vector<int>& out) const {
  out.clear();
  for (size_t e = 0; e < extents_.size(); ++e) {
    const LinkExtent& extent = extents_[e];
    if (!skip_link.empty() && skip_link[static_cast<size_t>(extent.link)]) continue;
    // the box's point nearest the extent's centre is no farther from it than any point of the
    // box, componentwise and so (rounding being monotone) in the computed norm as well: a link
    // ruled out here is one spheres_near_point would skip for every point of the box
    const Vec3& c = placed.extent_centers[e];
    const Vec3 nearest = c.cwiseMax(lo).cwiseMin(hi);
    if (sphere_distance(nearest, 0.0, c, extent.radius).distance >= margin) continue;
    out.push_back(static_cast<int>(e));
  }
}

void CollisionModel::spheres_near_point_on(const PlacedSpheres& placed, const Vec3& p, double margin,
                                           const std::vector<int>& links, std::vector<PointContact>& out) const {
  for (int e : links) spheres_of_extent_near_point(placed, static_cast<size_t>(e), p, margin, out);
}

void CollisionModel::spheres_of_extent_near_point(const PlacedSpheres& placed, size_t e, const Vec3& p, double margin,
                                                  std::vector<PointContact>& out) const {
  const LinkExtent& extent = extents_[e];
  if (sphere_distance(p, 0.0, placed.extent_centers[e], extent.radius).distance >= margin) return;
  for (int b = extent.first; b < extent.last; ++b) {
    if (sphere_distance(p, 0.0, placed.bound_centers[static_cast<size_t>(b)], bounds_[static_cast<size_t>(b)].radius).distance >= margin)
      continue;
    for (int s : bounds_[static_cast<size_t>(b)].spheres) {
      const SphereDistance sd =
          sphere_distance(p, 0.0, placed.centers[static_cast<size_t>(s)], spheres_[static_cast<size_t>(s)].radius);
      if (sd.distance < margin) out.push_back({s, sd});
    }
  }
}

}  // namespace pliant
