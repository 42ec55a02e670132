#pragma once
/// @file
/// Sphere-based self-collision model: spheres fixed to links, the pairs to check, and the signed
/// distance of each pair d = |s_i - s_j| - (r_i + r_j) with its Jacobian in q.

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

/// Spheres and pairs. Pairs exclude spheres on the same rigid body (links joined by fixed joints)
/// and on bodies adjacent through one movable joint, plus explicitly ignored link pairs.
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
  /// Sphere index pairs (i < j) that are checked.
  const std::vector<std::pair<int, int>>& pairs() const { return pairs_; }
  /// Rigid-body id of each link (links joined by fixed joints share one).
  const std::vector<int>& body_of_link() const { return body_of_link_; }

  /// World centres of all spheres (#S x 3). @pre forward_kinematics on data.
  void centers(const RobotData& data, Eigen::Ref<MatX3> out) const;
  /// Signed distances of all pairs (m; negative = overlap). @pre forward_kinematics.
  void distances(const RobotData& data, Eigen::Ref<VecX> out) const;
  /// Jacobian of the distances (#pairs x nq). @pre forward_kinematics.
  void distance_jacobian(const RobotModel& model, const RobotData& data, Eigen::Ref<MatX> out) const;
  /// Indices of the pairs closer than margin (m).
  std::vector<int> pairs_within(const RobotData& data, double margin) const;

 private:
  std::vector<CollisionSphere> spheres_;
  std::vector<std::pair<int, int>> pairs_;
  std::vector<int> body_of_link_;
  int nq_ = 0;
};

}  // namespace pliant
