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
/// @throws std::invalid_argument when q has the wrong size or is not finite.
void forward_kinematics(const RobotModel& model, RobotData& data, ConstRef<VecX> q);

/// 3 x nq Jacobian of the point p_local (link frame, m) fixed in `link`. @pre forward_kinematics.
void point_jacobian(const RobotModel& model, const RobotData& data, int link, const Vec3& p_local,
                    Eigen::Ref<Mat3X> J);

/// 3k x nq Jacobian of k points (rows of points_local, link frame) fixed in `link`: rows
/// 3i..3i+2 belong to point i.
void points_jacobian(const RobotModel& model, const RobotData& data, int link, ConstRef<MatX3> points_local,
                     Eigen::Ref<MatX> J);

/// 6 x nq Jacobian of the frame `offset` (in the link frame) attached to `link`.
void frame_jacobian(const RobotModel& model, const RobotData& data, int link, const Eigen::Isometry3d& offset,
                    Eigen::Ref<Mat6X> J);

/// World position of a point fixed in a link. @pre forward_kinematics.
inline Vec3 point_position(const RobotData& data, int link, const Vec3& p_local) {
  return data.link_poses[static_cast<size_t>(link)] * p_local;
}

}  // namespace pliant
