#pragma once
/// @file
/// Forward kinematics and analytic Jacobians. Call forward_kinematics first; the Jacobian
/// functions read the link poses and joint axes it stored in RobotData and do not allocate.
///
/// Jacobian convention (Pinocchio's LOCAL_WORLD_ALIGNED): columns are d/dq_k; a point Jacobian
/// gives the world-frame velocity of a point fixed in a link; a frame Jacobian stacks the
/// world-frame linear velocity of the frame origin (rows 0-2) over the world-frame angular
/// velocity (rows 3-5). Both are expressed in world axes, not in the link frame.

#include <pliant/kinematics/robot_model.hpp>

namespace pliant {

using Mat3X = Eigen::Matrix<double, 3, Eigen::Dynamic>;
using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;

/// World poses of all links at q (size nq, rad or m) into data.
/// @throws std::invalid_argument when q has the wrong size or is not finite, or when data was
/// made for another model.
void forward_kinematics(const RobotModel& model, RobotData& data, ConstRef<VecX> q);

/// forward_kinematics unless data already holds the FK of exactly this q (bitwise equal), so
/// that several Jacobians at one q cost one FK. Same checks and exceptions.
void update_forward_kinematics(const RobotModel& model, RobotData& data, ConstRef<VecX> q);

/// 3 x nq Jacobian of the point p_local (link frame, m) fixed in `link`. @pre forward_kinematics.
/// The Jacobians throw std::invalid_argument for a NaN point or offset, or data that is not
/// this model's or holds no FK yet, and std::out_of_range for a bad link index.
void point_jacobian(const RobotModel& model, const RobotData& data, int link, const Vec3& p_local,
                    Eigen::Ref<Mat3X> J);

/// 3k x nq Jacobian of k points (rows of points_local, link frame) fixed in `link`: rows
/// 3i..3i+2 belong to point i.
void points_jacobian(const RobotModel& model, const RobotData& data, int link, ConstRef<MatX3> points_local,
                     Eigen::Ref<MatX> J);

/// 6 x nq Jacobian of the frame `offset` (in the link frame) attached to `link`.
void frame_jacobian(const RobotModel& model, const RobotData& data, int link, const Eigen::Isometry3d& offset,
                    Eigen::Ref<Mat6X> J);

/// A rigid transform from a 4x4 matrix. @param[in] what names the argument in messages.
/// @throws std::invalid_argument when M has NaN or infinity, a last row other than (0, 0, 0, 1),
/// or a top-left block that is not a rotation (scaled, sheared, mirrored; tolerance 1e-6).
Eigen::Isometry3d rigid_transform(ConstRef<Eigen::Matrix4d> M, const char* what);

/// World position of a point fixed in a link. @pre forward_kinematics.
inline Vec3 point_position(const RobotData& data, int link, const Vec3& p_local) {
  return data.link_poses[static_cast<size_t>(link)] * p_local;
}

}  // namespace pliant
