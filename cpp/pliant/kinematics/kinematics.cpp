#include "kinematics.hpp"

#include <pliant/common/errors.hpp>

namespace pliant {
namespace {

void check_link(const RobotModel& model, int link) {
  if (link < 0 || link >= model.num_links())
    throw_out_of_range("link index ", link, " outside [0, ", model.num_links(), ")");
}

// a workspace made for another model would be read and written out of bounds
void check_data(const RobotModel& model, const RobotData& data, const char* where) {
  if (data.link_poses.size() != static_cast<size_t>(model.num_links()) ||
      data.joint_axes.size() != static_cast<size_t>(model.num_joints()) ||
      data.joint_origins.size() != static_cast<size_t>(model.num_joints()))
    throw_invalid(where, ": the RobotData was made for another model (", data.link_poses.size(), " links, ",
                  data.joint_axes.size(), " joints; robot '", model.name(), "' has ", model.num_links(), " links, ",
                  model.num_joints(), " joints)");
}

// the Jacobians read what forward_kinematics stored
void check_data_ready(const RobotModel& model, const RobotData& data, const char* where) {
  check_data(model, data, where);
  if (!data.valid) throw_invalid(where, ": call forward_kinematics first");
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
  check_data(model, data, "forward_kinematics");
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

void update_forward_kinematics(const RobotModel& model, RobotData& data, ConstRef<VecX> q) {
  // exact comparison on purpose: any change of q, however small, must move the links
  if (data.valid && q.size() == data.q.size() && q.size() == model.nq() &&
      data.link_poses.size() == static_cast<size_t>(model.num_links()) && q == data.q)
    return;
  forward_kinematics(model, data, q);
}

void point_jacobian(const RobotModel& model, const RobotData& data, int link, const Vec3& p_local,
                    Eigen::Ref<Mat3X> J) {
  check_link(model, link);
  check_data_ready(model, data, "point_jacobian");
  if (!p_local.allFinite()) throw_invalid("point_jacobian: the point contains NaN or infinity");
  PLIANT_CHECK_SIZE(J.cols(), model.nq(), "point_jacobian: columns of J");
  J.setZero();
  add_point_columns(model, data, link, point_position(data, link, p_local), J);
}

void points_jacobian(const RobotModel& model, const RobotData& data, int link, ConstRef<MatX3> points_local,
                     Eigen::Ref<MatX> J) {
  check_link(model, link);
  check_data_ready(model, data, "points_jacobian");
  if (!points_local.allFinite()) throw_invalid("points_jacobian: the points contain NaN or infinity");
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
  check_data_ready(model, data, "frame_jacobian");
  if (!offset.matrix().allFinite()) throw_invalid("frame_jacobian: the frame offset contains NaN or infinity");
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

namespace pliant {

Eigen::Isometry3d rigid_transform(ConstRef<Eigen::Matrix4d> M, const char* what) {
  if (!M.allFinite()) throw_invalid(what, ": the 4x4 transform contains NaN or infinity");
  if ((M.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9)
    throw_invalid(what, ": the last row of a 4x4 transform must be (0, 0, 0, 1), got (", M(3, 0), ", ", M(3, 1), ", ",
                  M(3, 2), ", ", M(3, 3), ")");
  const Eigen::Matrix3d R = M.topLeftCorner<3, 3>();
  const double orthogonality = (R.transpose() * R - Eigen::Matrix3d::Identity()).norm();
  // a scaled or sheared "rotation" would scale the Jacobian's lever arms without a word
  if (orthogonality > 1e-6 || R.determinant() < 0.0)
    throw_invalid(what, ": the rotation part of the 4x4 transform is not a rotation (|R^T R - I| = ", orthogonality,
                  ", det R = ", R.determinant(), "); scaled, sheared or mirrored frames are not rigid");
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = M.topRightCorner<3, 1>();
  return T;
}

}  // namespace pliant
