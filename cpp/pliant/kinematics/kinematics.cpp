#include "kinematics.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {
namespace {

void check_link(const RobotModel& model, int link) {
  if (link < 0 || link >= model.num_links())
    throw_out_of_range("link index ", link, " outside [0, ", model.num_links(), ")");
}

// Adds the linear part of the point Jacobian of the world point p to J (3 x nq).
template <typename Derived>
void add_point_columns(const RobotModel& model, const RobotData& data, int link, const Vec3& p,
                       Eigen::MatrixBase<Derived>& J) {
  for (int j : model.support(link)) {
    const Joint& jt = model.joints()[static_cast<size_t>(j)];
    const Vec3& a = data.joint_axes[static_cast<size_t>(j)];
    if (jt.type == JointType::PRISMATIC)
      J.col(jt.q_index) += jt.multiplier * a;
    else
      J.col(jt.q_index) += jt.multiplier * a.cross(p - data.joint_origins[static_cast<size_t>(j)]);
  }
}

}  // namespace

void forward_kinematics(const RobotModel& model, RobotData& data, ConstRef<VecX> q) {
  PLIANT_CHECK_SIZE(q.size(), model.nq(), "forward_kinematics: size of q");
  if (!q.allFinite()) throw_invalid("forward_kinematics: q contains NaN or infinity");
  data.q = q;
  const auto& joints = model.joints();
  data.link_poses[0].setIdentity();
  for (size_t j = 0; j < joints.size(); ++j) {
    const Joint& jt = joints[j];
    const Eigen::Isometry3d frame = data.link_poses[static_cast<size_t>(jt.parent_link)] * jt.origin;
    data.joint_origins[j] = frame.translation();
    data.joint_axes[j] = frame.linear() * jt.axis;
    Eigen::Isometry3d& child = data.link_poses[static_cast<size_t>(jt.child_link)];
    if (jt.type == JointType::FIXED) {
      child = frame;
      continue;
    }
    const double value = jt.multiplier * q[jt.q_index] + jt.offset;
    if (jt.type == JointType::PRISMATIC) {
      child = frame;
      child.translation() += value * data.joint_axes[j];
    } else {
      child.linear() = frame.linear() * Eigen::AngleAxisd(value, jt.axis).toRotationMatrix();
      child.translation() = frame.translation();
    }
  }
  data.valid = true;
}

void point_jacobian(const RobotModel& model, const RobotData& data, int link, const Vec3& p_local,
                    Eigen::Ref<Mat3X> J) {
  check_link(model, link);
  PLIANT_CHECK_SIZE(J.cols(), model.nq(), "point_jacobian: columns of J");
  J.setZero();
  add_point_columns(model, data, link, point_position(data, link, p_local), J);
}

void points_jacobian(const RobotModel& model, const RobotData& data, int link, ConstRef<MatX3> points_local,
                     Eigen::Ref<MatX> J) {
  check_link(model, link);
  PLIANT_CHECK_SIZE(J.rows(), 3 * points_local.rows(), "points_jacobian: rows of J");
  PLIANT_CHECK_SIZE(J.cols(), model.nq(), "points_jacobian: columns of J");
  J.setZero();
  for (Eigen::Index i = 0; i < points_local.rows(); ++i) {
    auto block = J.middleRows<3>(3 * i);
    add_point_columns(model, data, link, point_position(data, link, points_local.row(i).transpose()), block);
  }
}

void frame_jacobian(const RobotModel& model, const RobotData& data, int link, const Eigen::Isometry3d& offset,
                    Eigen::Ref<Mat6X> J) {
  check_link(model, link);
  PLIANT_CHECK_SIZE(J.cols(), model.nq(), "frame_jacobian: columns of J");
  J.setZero();
  const Vec3 p = data.link_poses[static_cast<size_t>(link)] * offset.translation();
  auto top = J.topRows<3>();
  add_point_columns(model, data, link, p, top);
  for (int j : model.support(link)) {
    const Joint& jt = model.joints()[static_cast<size_t>(j)];
    if (jt.type != JointType::PRISMATIC) J.col(jt.q_index).tail<3>() += jt.multiplier * data.joint_axes[static_cast<size_t>(j)];
  }
}

}  // namespace pliant
