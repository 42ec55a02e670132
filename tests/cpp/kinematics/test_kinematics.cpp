#include <pliant/kinematics/kinematics.hpp>
#include <pliant/kinematics/urdf_loader.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <random>

namespace pliant {
namespace {

// A tree with every joint kind: revolute, continuous, prismatic, fixed, a mimic joint and a
// branch, origins with rotations.
const char* kTestRobot = R"(<?xml version="1.0"?>
<robot name="all_kinds">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tool"/>
  <link name="b1"/><link name="b2"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 0 0.2" rpy="0.3 -0.2 0.5"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.3 0" rpy="1.5707963267948966 0 0"/><axis xyz="0.6 0 0.8"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0.1" rpy="0 0.4 0"/><axis xyz="0 1 0"/><limit lower="-0.1" upper="0.3" velocity="1" effort="1"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0 0 0.15" rpy="0 0 3.14159"/></joint>
  <joint name="k1" type="revolute"><parent link="l1"/><child link="b1"/>
    <origin xyz="0 -0.2 0.05"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
  <joint name="k2" type="revolute"><parent link="b1"/><child link="b2"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" velocity="1" effort="1"/>
    <mimic joint="j1" multiplier="-0.5" offset="0.1"/></joint>
</robot>
)";

Eigen::Isometry3d fk_link(const RobotModel& m, const VecX& q, int link) {
  RobotData d(m);
  forward_kinematics(m, d, q);
  return d.link_poses[static_cast<size_t>(link)];
}

TEST(Kinematics, PlanarArmMatchesHandComputation) {
  // two links of lengths 0.4 and 0.3 in the x-y plane
  const RobotModel m = load_urdf_string(R"(<robot name="planar">
    <link name="base"/><link name="upper"/><link name="fore"/><link name="hand"/>
    <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 0 1"/>
      <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
    <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
      <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
    <joint name="wrist" type="fixed"><parent link="fore"/><child link="hand"/><origin xyz="0.3 0 0"/></joint>
  </robot>)");
  for (double a : {0.0, 0.7, -1.2})
    for (double b : {0.0, 0.5, 2.0}) {
      VecX q(2);
      q << a, b;
      const Vec3 p = fk_link(m, q, m.link_index("hand")).translation();
      EXPECT_NEAR(p.x(), 0.4 * std::cos(a) + 0.3 * std::cos(a + b), 1e-15);
      EXPECT_NEAR(p.y(), 0.4 * std::sin(a) + 0.3 * std::sin(a + b), 1e-15);
      EXPECT_NEAR(p.z(), 0.0, 1e-15);
    }
}

TEST(Kinematics, MimicAndBranchCoordinates) {
  const RobotModel m = load_urdf_string(kTestRobot);
  EXPECT_EQ(m.nq(), 4);  // j1, j2, j3, k1; k2 mimics j1
  // depth-first, children in document order: the j-chain, then the k-branch
  EXPECT_EQ(m.coordinate_names(), (std::vector<std::string>{"j1", "j2", "j3", "k1"}));
  EXPECT_EQ(m.joints()[static_cast<size_t>(m.joint_index("k2"))].q_index, m.coordinate_index("j1"));
  EXPECT_TRUE(std::isinf(m.upper_limits()[1]) || m.upper_limits()[1] > 1e299);  // continuous
}

void check_jacobians(const RobotModel& m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  RobotData d(m);
  const double h = 1e-6;
  for (int trial = 0; trial < 5; ++trial) {
    VecX q(m.nq());
    for (int k = 0; k < m.nq(); ++k) {
      const double lo = std::max(m.lower_limits()[k], -3.0), hi = std::min(m.upper_limits()[k], 3.0);
      q[k] = lo + (hi - lo) * 0.5 * (u(rng) + 1.0);
    }
    forward_kinematics(m, d, q);
    for (int link = 0; link < m.num_links(); ++link) {
      const Vec3 p_local(u(rng) * 0.1, u(rng) * 0.1, u(rng) * 0.1);
      Mat3X J(3, m.nq());
      point_jacobian(m, d, link, p_local, J);
      Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
      offset.translation() = p_local;
      Mat6X F(6, m.nq());
      frame_jacobian(m, d, link, offset, F);
      EXPECT_LT((F.topRows<3>() - J).norm(), 1e-14);
      for (int k = 0; k < m.nq(); ++k) {
        VecX qp = q, qm = q;
        qp[k] += h;
        qm[k] -= h;
        const Eigen::Isometry3d Tp = fk_link(m, qp, link), Tm = fk_link(m, qm, link);
        const Vec3 fd = (Tp * p_local - Tm * p_local) / (2 * h);
        EXPECT_LT((J.col(k) - fd).norm(), 1e-8) << "link " << m.links()[static_cast<size_t>(link)].name << " q" << k;
        // angular velocity: skew part of dR/dq R^T
        const Mat3 dR = (Tp.linear() - Tm.linear()) / (2 * h);
        const Mat3 W = dR * fk_link(m, q, link).linear().transpose();
        const Vec3 w(W(2, 1), W(0, 2), W(1, 0));
        EXPECT_LT((F.col(k).tail<3>() - w).norm(), 1e-8) << "link " << link << " q" << k;
      }
    }
  }
}

TEST(Kinematics, JacobiansMatchFiniteDifferences) { check_jacobians(load_urdf_string(kTestRobot), 3); }

TEST(Kinematics, YumiJacobiansMatchFiniteDifferences) {
  const RobotModel yumi = load_urdf_file(std::string(PLIANT_SOURCE_DIR) + "/meshes/yumi/yumi.urdf");
  EXPECT_EQ(yumi.nq(), 14);
  check_jacobians(yumi, 11);
}

TEST(Kinematics, PointsJacobianStacksPointJacobians) {
  const RobotModel m = load_urdf_string(kTestRobot);
  RobotData d(m);
  VecX q(m.nq());
  q << 0.3, -0.4, 0.2, 0.1;
  forward_kinematics(m, d, q);
  MatX3 pts(3, 3);
  pts << 0.01, 0.02, 0.03, -0.1, 0.0, 0.2, 0.0, 0.0, 0.0;
  const int link = m.link_index("tool");
  MatX J(9, m.nq());
  points_jacobian(m, d, link, pts, J);
  for (int i = 0; i < 3; ++i) {
    Mat3X Ji(3, m.nq());
    point_jacobian(m, d, link, pts.row(i).transpose(), Ji);
    EXPECT_LT((J.middleRows<3>(3 * i) - Ji).norm(), 1e-15);
  }
}

TEST(Kinematics, RejectsBadConfigurations) {
  const RobotModel m = load_urdf_string(kTestRobot);
  RobotData d(m);
  EXPECT_THROW(forward_kinematics(m, d, VecX::Zero(3)), std::invalid_argument);
  VecX q = VecX::Zero(m.nq());
  q[1] = std::nan("");
  EXPECT_THROW(forward_kinematics(m, d, q), std::invalid_argument);
  Mat3X J(3, m.nq());
  EXPECT_THROW(point_jacobian(m, d, 99, Vec3::Zero(), J), std::out_of_range);
}

void expect_invalid(const std::function<void()>& call, const std::string& fragment) {
  try {
    call();
    FAIL() << "expected an error containing '" << fragment << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(Kinematics, RejectsNonFinitePointsAndOffsets) {
  const RobotModel m = load_urdf_string(kTestRobot);
  RobotData d(m);
  Mat3X J3(3, m.nq());
  Mat6X J6(6, m.nq());
  expect_invalid([&] { point_jacobian(m, d, 1, Vec3::Zero(), J3); }, "call forward_kinematics first");
  forward_kinematics(m, d, VecX::Zero(m.nq()));
  const Vec3 nan_point(0.0, std::nan(""), 0.0);
  expect_invalid([&] { point_jacobian(m, d, 1, nan_point, J3); }, "point contains NaN");
  MatX3 pts = MatX3::Zero(2, 3);
  pts(1, 2) = std::numeric_limits<double>::infinity();
  MatX Jp(6, m.nq());
  expect_invalid([&] { points_jacobian(m, d, 1, pts, Jp); }, "points contain NaN");
  Eigen::Isometry3d offset = Eigen::Isometry3d::Identity();
  offset.translation() = nan_point;
  expect_invalid([&] { frame_jacobian(m, d, 1, offset, J6); }, "offset contains NaN");
}

TEST(Kinematics, RigidTransformRefusesScaledShearedAndBadRows) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topRightCorner<3, 1>() << 0.1, 0.2, 0.3;
  EXPECT_LT((rigid_transform(M, "offset").matrix() - M).norm(), 1e-15);
  Eigen::Matrix4d scaled = M;
  scaled.topLeftCorner<3, 3>() *= 2.0;
  expect_invalid([&] { rigid_transform(scaled, "offset"); }, "offset: the rotation part of the 4x4 transform is not a rotation");
  Eigen::Matrix4d mirrored = M;
  mirrored(0, 0) = -1.0;
  expect_invalid([&] { rigid_transform(mirrored, "offset"); }, "not a rotation");
  Eigen::Matrix4d projective = M;
  projective(3, 0) = 0.5;
  expect_invalid([&] { rigid_transform(projective, "offset"); }, "last row");
  Eigen::Matrix4d nan = M;
  nan(1, 1) = std::nan("");
  expect_invalid([&] { rigid_transform(nan, "offset"); }, "NaN");
}

TEST(Kinematics, DataOfAnotherModelIsRefused) {
  const RobotModel m = load_urdf_string(kTestRobot);
  const RobotModel small = load_urdf_string(R"(<robot name="one"><link name="base"/><link name="a"/>
    <joint name="j" type="continuous"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint></robot>)");
  RobotData other(small);
  expect_invalid([&] { forward_kinematics(m, other, VecX::Zero(m.nq())); }, "RobotData was made for another model");
  forward_kinematics(small, other, VecX::Zero(1));
  Mat3X J(3, m.nq());
  expect_invalid([&] { point_jacobian(m, other, 1, Vec3::Zero(), J); }, "another model");
}

TEST(Kinematics, UpdateRunsForwardKinematicsOnlyWhenQChanges) {
  const RobotModel m = load_urdf_string(kTestRobot);
  RobotData d(m);
  VecX q(m.nq());
  q << 0.3, -0.4, 0.2, 0.1;
  update_forward_kinematics(m, d, q);
  const Eigen::Isometry3d at_q = d.link_poses[4];
  // a planted pose survives an update at the same q, and is replaced when q changes at all
  d.link_poses[4].translation().x() += 1.0;
  update_forward_kinematics(m, d, q);
  EXPECT_EQ(d.link_poses[4].translation().x(), at_q.translation().x() + 1.0);
  VecX q2 = q;
  q2[2] = std::nextafter(q2[2], 1.0);
  update_forward_kinematics(m, d, q2);
  EXPECT_LT((d.link_poses[4].matrix() - fk_link(m, q2, 4).matrix()).norm(), 1e-15);
  q2[0] = std::nan("");
  EXPECT_THROW(update_forward_kinematics(m, d, q2), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
