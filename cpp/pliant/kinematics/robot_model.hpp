#pragma once
/// @file
/// Immutable robot model (links, joints, limits) and its workspace, Pinocchio's Model/Data split.

#include <pliant/common/types.hpp>

#include <string>
#include <vector>

namespace pliant {

enum class JointType { FIXED, REVOLUTE, CONTINUOUS, PRISMATIC };

/// Name of a joint type as URDF writes it ("revolute", ...).
const char* to_string(JointType t);

/// Visual shape of a link, for display (geometry in the link frame, metres).
struct VisualShape {
  enum class Kind { BOX, CYLINDER, SPHERE, MESH };
  Kind kind = Kind::BOX;
  Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();  ///< shape frame in the link frame
  Vec3 size = Vec3::Zero();   ///< box: edge lengths; cylinder: (radius, radius, length) along z; sphere: (r, r, r)
  std::string mesh_path;      ///< mesh file as written in the URDF (MESH only)
  Vec3 mesh_scale = Vec3::Ones();
  Eigen::Vector4d rgba = Eigen::Vector4d(0.7, 0.7, 0.7, 1.0);
};

struct Link {
  std::string name;
  int parent_joint = -1;  ///< index into joints(), -1 for the root
  std::vector<VisualShape> visuals;
  /// the link's collision geometry as the URDF gives it (same description as a visual; the
  /// colour is unused). Sphere fitting reads it; the collision checks use spheres.
  std::vector<VisualShape> collisions;
};

struct Joint {
  std::string name;
  JointType type = JointType::FIXED;
  int parent_link = -1;
  int child_link = -1;
  Eigen::Isometry3d origin = Eigen::Isometry3d::Identity();  ///< joint frame in the parent link frame at q = 0
  Vec3 axis = Vec3::UnitZ();  ///< unit axis in the joint frame
  int q_index = -1;           ///< coordinate driving the joint; -1 for fixed joints
  /// joint value = multiplier * q[q_index] + offset (mimic joints). Built from the URDF's
  /// multiplier and offset; for a mimic of a mimic, composed down to the coordinate joint.
  double multiplier = 1.0;
  double offset = 0.0;
  bool is_mimic = false;
  std::string mimic_of;       ///< the joint a mimic joint follows, as the URDF names it (may be a mimic)
  double lower = -1e300, upper = 1e300;  ///< position limits (rad or m); +-1e300 when unbounded
  double velocity_limit = 0.0;           ///< rad/s or m/s, 0 when the URDF gives none
  double effort_limit = 0.0;
};

/// A kinematic tree: links, and joints in topological order (a joint's parent link is reached
/// by earlier joints). The coordinate vector q has one entry per movable, non-mimic joint, in
/// that order. Immutable once built; see load_urdf_file / load_urdf_string.
class RobotModel {
 public:
  RobotModel(std::string name, std::vector<Link> links, std::vector<Joint> joints);

  const std::string& name() const { return name_; }
  int num_links() const { return static_cast<int>(links_.size()); }
  int num_joints() const { return static_cast<int>(joints_.size()); }
  /// Number of coordinates (movable, non-mimic joints).
  int nq() const { return nq_; }
  const std::vector<Link>& links() const { return links_; }
  const std::vector<Joint>& joints() const { return joints_; }
  /// Link names in link index order (root first).
  std::vector<std::string> link_names() const;
  /// Names of the joints driving q, in q order.
  std::vector<std::string> coordinate_names() const;
  /// @throws std::out_of_range listing the known names.
  int link_index(const std::string& name) const;
  int joint_index(const std::string& name) const;
  /// Index in q of a coordinate joint by name. @throws std::out_of_range.
  int coordinate_index(const std::string& name) const;
  /// Position limits (nq), velocity limits (nq) of the coordinates.
  VecX lower_limits() const;
  VecX upper_limits() const;
  VecX velocity_limits() const;
  /// Joints whose value depends on q and that move link `link` (its support chain, root first).
  const std::vector<int>& support(int link) const { return support_[static_cast<size_t>(link)]; }
  /// Coordinate joint index of each q entry.
  const std::vector<int>& coordinate_joints() const { return coordinate_joints_; }

 private:
  std::string name_;
  std::vector<Link> links_;
  std::vector<Joint> joints_;
  int nq_ = 0;
  std::vector<int> coordinate_joints_;
  std::vector<std::vector<int>> support_;
};

/// Preallocated workspace of forward kinematics for one model (not thread-safe; one per thread).
struct RobotData {
  explicit RobotData(const RobotModel& model);
  VecX q;                                          ///< the configuration of the last FK
  std::vector<Eigen::Isometry3d> link_poses;       ///< world pose of each link frame
  std::vector<Vec3> joint_axes;                    ///< world axis of each joint
  std::vector<Vec3> joint_origins;                 ///< world origin of each joint frame
  bool valid = false;                              ///< FK has run
};

}  // namespace pliant
