#pragma once
/// @file
/// Sphere-based collision model: spheres fixed to links, the pairs to check, and the signed
/// distance of each pair d = |s_i - s_j| - (r_i + r_j) with its Jacobian in q. sphere_distance
/// is the one kernel for a signed sphere-sphere (or point-sphere) distance and its direction;
/// the self-collision barrier, the Ipopt constraints and the object-robot clearance all use it.

#include <pliant/kinematics/kinematics.hpp>

#include <string>
#include <utility>
#include <vector>

namespace pliant {

struct CollisionSphere {
  int link = -1;           ///< link index
  Vec3 center;             ///< centre in the link frame (m)
  double radius = 0.0;     ///< (m), > 0
};

/// Signed distance of two spheres and the unit direction from b to a, along which the distance
/// grows: d(c_a) = |c_a - c_b| - r_a - r_b, dd/dc_a = normal, dd/dc_b = -normal.
struct SphereDistance {
  double distance = 0.0;
  Vec3 normal = Vec3::UnitZ();
};

/// The kernel. A point is a sphere of radius 0. Coincident centres have no direction; any unit
/// vector is then a valid subgradient and +z is returned.
inline SphereDistance sphere_distance(const Vec3& center_a, double radius_a, const Vec3& center_b, double radius_b) {
  const Vec3 d = center_a - center_b;
  const double len = d.norm();
  SphereDistance out;
  out.distance = len - radius_a - radius_b;
  if (len > 1e-12) out.normal = d / len;
  return out;
}

/// A checked pair closer than some margin: its index in pairs(), distance and direction.
struct SphereContact {
  int pair = -1;
  SphereDistance distance;
};

/// A sphere near a point: its index, and the signed distance of the point from it (normal from
/// the sphere's centre towards the point).
struct PointContact {
  int sphere = -1;
  SphereDistance distance;
};

/// Sphere centres and link bounds in the world at one configuration (CollisionModel::place).
struct PlacedSpheres {
  std::vector<Vec3> centers;        ///< per sphere
  std::vector<Vec3> bound_centers;  ///< per cluster of spheres
  std::vector<Vec3> extent_centers; ///< per link that carries spheres
};

/// Spheres and pairs. Pairs exclude spheres on the same rigid body (links joined by fixed joints)
/// and on bodies adjacent through one movable joint, plus explicitly ignored link pairs (only
/// the spheres of those two links: other links of the same rigid body stay checked).
class CollisionModel {
 public:
  /// @throws std::invalid_argument for a bad link index or radius.
  CollisionModel(const RobotModel& model, std::vector<CollisionSphere> spheres,
                 const std::vector<std::pair<int, int>>& ignored_link_pairs = {});

  /// Read the text format ("sphere <link> x y z r" and "ignore <link_a> <link_b>" lines; '#'
  /// comments). @throws std::invalid_argument naming the file and line of a bad entry.
  static CollisionModel from_file(const RobotModel& model, const std::string& path);
  static CollisionModel from_string(const RobotModel& model, const std::string& text,
                                    const std::string& source = "<string>");

  int num_spheres() const { return static_cast<int>(spheres_.size()); }
  int num_pairs() const { return static_cast<int>(pairs_.size()); }
  const std::vector<CollisionSphere>& spheres() const { return spheres_; }
  /// Sphere index pairs (i < j) that are checked, grouped by link pair.
  const std::vector<std::pair<int, int>>& pairs() const { return pairs_; }
  /// Rigid-body id of each link (links joined by fixed joints share one).
  const std::vector<int>& body_of_link() const { return body_of_link_; }

  /// World centres of all spheres (#S x 3). @pre forward_kinematics on data.
  void centers(const RobotData& data, Eigen::Ref<MatX3> out) const;
  /// Signed distances of all pairs (m; negative = overlap). @pre forward_kinematics.
  void distances(const RobotData& data, Eigen::Ref<VecX> out) const;
  /// Jacobian of the distances (#pairs x nq). @pre forward_kinematics.
  void distance_jacobian(const RobotModel& model, const RobotData& data, Eigen::Ref<MatX> out) const;
  /// Gradient in q (size nq) of the distance of one pair. @pre forward_kinematics.
  void pair_gradient(const RobotModel& model, const RobotData& data, int pair, Eigen::Ref<VecX> out) const;
  /// The pairs closer than margin (m), with distances. The spheres of each link are grouped in
  /// clusters of at most 16 nearby spheres; cluster pairs whose bounding spheres are farther
  /// apart than margin are skipped whole, so this costs far less than distances().
  std::vector<SphereContact> contacts_within(const RobotData& data, double margin) const;
  /// Indices of the pairs closer than margin (m).
  std::vector<int> pairs_within(const RobotData& data, double margin) const;

  /// World sphere centres and link bounds at the configuration of data. @pre forward_kinematics.
  void place(const RobotData& data, PlacedSpheres& out) const;
  /// The spheres closer than margin (m) to the world point p, skipping the spheres of links with
  /// skip_link[link] != 0 (skip_link empty: none skipped), appended to out. Clusters whose
  /// bounding spheres are farther than margin are skipped whole.
  void spheres_near_point(const PlacedSpheres& placed, const Vec3& p, double margin, const std::vector<char>& skip_link,
                          std::vector<PointContact>& out) const;
  /// The links (indices into the placed extents) that may carry a sphere closer than margin to
  /// some point of the axis-aligned box [lo, hi], skip_link as above, into out: a whole point
  /// set's broad phase, so that each of its points looks at those links only.
  void links_near_box(const PlacedSpheres& placed, const Vec3& lo, const Vec3& hi, double margin,
                      const std::vector<char>& skip_link, std::vector<int>& out) const;
  /// spheres_near_point over the links links_near_box gave for a box holding p: the same
  /// contacts in the same order, without looking at the links that box rules out.
  void spheres_near_point_on(const PlacedSpheres& placed, const Vec3& p, double margin, const std::vector<int>& links,
                             std::vector<PointContact>& out) const;

 private:
  struct LinkBound {  // a sphere around a cluster of spheres of one link, in its frame
    int link = -1;
    Vec3 center = Vec3::Zero();
    double radius = 0.0;
    std::vector<int> spheres;
  };
  struct LinkExtent {  // a sphere around all clusters [first, last) of one link, in its frame
    int link = -1;
    Vec3 center = Vec3::Zero();
    double radius = 0.0;
    int first = 0, last = 0;
  };
  // the spheres of extents_[e] closer than margin to p, appended to out
  void spheres_of_extent_near_point(const PlacedSpheres& placed, size_t e, const Vec3& p, double margin,
                                    std::vector<PointContact>& out) const;
  struct PairBlock {  // the pairs [begin, end) between the spheres of two clusters
    int bound_a = -1, bound_b = -1;
    int begin = 0, end = 0;
  };
  std::vector<CollisionSphere> spheres_;
  std::vector<std::pair<int, int>> pairs_;
  std::vector<int> body_of_link_;
  std::vector<LinkBound> bounds_;
  std::vector<LinkExtent> extents_;
  std::vector<PairBlock> blocks_;
  int nq_ = 0;
};

}  // namespace pliant
