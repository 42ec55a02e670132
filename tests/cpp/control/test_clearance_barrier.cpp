// The object-robot clearance barrier against finite differences and a brute-force clearance.

#include <pliant/control/clearance_barrier.hpp>
#include <pliant/kinematics/urdf_loader.hpp>

#include <gtest/gtest.h>

#include <memory>
#include <random>

namespace pliant {
namespace {

// A base, a two-joint arm and a tool fixed to its last link (the "gripper").
const char* kArm = R"(<robot name="arm">
  <link name="base"/><link name="upper"/><link name="fore"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="t" type="fixed"><parent link="fore"/><child link="tool"/><origin xyz="0.25 0 0"/></joint>
</robot>)";

const char* kSpheres = R"(sphere base 0 0 0.05 0.06
sphere upper 0.1 0 0 0.04
sphere upper 0.22 0 0 0.04
sphere fore 0.12 0 0 0.035
sphere tool 0 0 0 0.03
)";

struct Fixture {
  std::shared_ptr<const RobotModel> robot = std::make_shared<RobotModel>(load_urdf_string(kArm));
  std::shared_ptr<const CollisionModel> collision =
      std::make_shared<CollisionModel>(CollisionModel::from_string(*robot, kSpheres));
  VecX theta = (VecX(2) << 0.3, -0.4).finished();
  // nodes scattered around the spheres so that several sit inside, in the cubic and quadratic
  // parts of the barrier; node 0 is "gripped" and left out
  VecX x;
  VecXi nodes;
  Fixture() {
    RobotData d(*robot);
    forward_kinematics(*robot, d, theta);
    std::mt19937 rng(5);
    std::normal_distribution<double> n(0.0, 1.0);
    const int per_sphere = 6;
    x.resize(3 * (1 + per_sphere * collision->num_spheres()));
    x.head<3>() = point_position(d, robot->link_index("tool"), Vec3::Zero());
    nodes.resize(per_sphere * collision->num_spheres());
    int k = 1;
    for (const auto& s : collision->spheres())
      for (int i = 0; i < per_sphere; ++i, ++k) {
        Vec3 dir(n(rng), n(rng), n(rng));
        dir.normalize();
        const double depth = -0.012 + 0.004 * i;  // from 12 mm inside to 8 mm outside
        x.segment<3>(3 * k) = point_position(d, s.link, s.center) + (s.radius + depth) * dir;
        nodes[k - 1] = k;
      }
  }
  ClearanceBarrier barrier(bool skip_tool) const {
    std::vector<int> grips;
    if (skip_tool) grips.push_back(robot->link_index("tool"));
    return ClearanceBarrier(robot, collision, nodes, x.size() / 3, grips, Barrier{1e4, 0.005, 0.0025});
  }
};

TEST(ClearanceBarrier, GradientMatchesFiniteDifferences) {
  const Fixture f;
  const ClearanceBarrier b = f.barrier(true);
  ASSERT_GT(b.value(f.x, f.theta), 0.0);
  VecX gx = VecX::Zero(f.x.size()), gt = VecX::Zero(2);
  b.add_gradient(f.x, f.theta, gx, gt);
  const double h = 1e-7;
  for (Index i = 0; i < f.x.size(); ++i) {
    VecX xp = f.x, xm = f.x;
    xp[i] += h;
    xm[i] -= h;
    const double fd = (b.value(xp, f.theta) - b.value(xm, f.theta)) / (2 * h);
    EXPECT_NEAR(gx[i], fd, 1e-5 * (1.0 + std::abs(fd))) << "x " << i;
  }
  for (Index k = 0; k < 2; ++k) {
    VecX tp = f.theta, tm = f.theta;
    tp[k] += h;
    tm[k] -= h;
    const double fd = (b.value(f.x, tp) - b.value(f.x, tm)) / (2 * h);
    EXPECT_NEAR(gt[k], fd, 1e-5 * (1.0 + std::abs(fd))) << "theta " << k;
  }
  EXPECT_GT(gt.norm(), 1e-3);  // the spheres' motion is part of the gradient
}

TEST(ClearanceBarrier, ResidualsAndTheirJacobianMatchFiniteDifferences) {
  const Fixture f;
  const ClearanceBarrier b = f.barrier(true);
  VecX r(b.num_residuals());
  b.residuals(f.x, f.theta, r);
  EXPECT_NEAR(0.5 * r.squaredNorm(), b.value(f.x, f.theta), 1e-12 * (1.0 + b.value(f.x, f.theta)));
  // x follows theta along an arbitrary sensitivity D: the total derivative of r
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  MatX D(f.x.size(), 2);
  for (Index i = 0; i < D.size(); ++i) D.data()[i] = u(rng);
  MatX J(b.num_residuals(), 2);
  b.residual_jacobian(f.x, f.theta, D, J);
  const double h = 1e-7;
  for (Index k = 0; k < 2; ++k) {
    VecX tp = f.theta, tm = f.theta;
    tp[k] += h;
    tm[k] -= h;
    VecX rp(r.size()), rm(r.size());
    b.residuals(f.x + h * D.col(k), tp, rp);
    b.residuals(f.x - h * D.col(k), tm, rm);
    const VecX fd = (rp - rm) / (2 * h);
    EXPECT_LT((J.col(k) - fd).norm(), 1e-5 * (1.0 + fd.norm())) << "theta " << k;
  }
  EXPECT_GT(J.norm(), 1e-3);
}

TEST(ClearanceBarrier, GripBodiesAreLeftOutAndClearanceIsTheClosestPair) {
  const Fixture f;
  const ClearanceBarrier with_tool = f.barrier(false), without_tool = f.barrier(true);
  EXPECT_GT(with_tool.value(f.x, f.theta), without_tool.value(f.x, f.theta));
  // brute force over the checked nodes and the spheres not on the tool's body (fore + tool)
  RobotData d(*f.robot);
  forward_kinematics(*f.robot, d, f.theta);
  const int tool = f.robot->link_index("tool"), fore = f.robot->link_index("fore");
  double best = 1e300;
  int best_node = -1, best_link = -1;
  for (Index k = 0; k < f.nodes.size(); ++k)
    for (const auto& s : f.collision->spheres()) {
      if (s.link == tool || s.link == fore) continue;
      const double g = (f.x.segment<3>(3 * f.nodes[k]) - point_position(d, s.link, s.center)).norm() - s.radius;
      if (g < best) {
        best = g;
        best_node = static_cast<int>(f.nodes[k]);
        best_link = s.link;
      }
    }
  const Clearance c = without_tool.clearance(f.x, f.theta);
  EXPECT_NEAR(c.distance, best, 1e-15);
  EXPECT_EQ(c.node, best_node);
  EXPECT_EQ(c.link, best_link);
  EXPECT_NE(c.link, tool);
  EXPECT_NE(c.link, fore);
  EXPECT_LT(c.distance, 0.0);
}

TEST(ClearanceBarrier, ClearanceIsTheClosestPairAmongManySpheres) {
  // clustered links (more spheres than a cluster holds) and node clouds near, around and far from
  // the arm: the search bounded by the closest pair so far finds the brute force's pair
  const auto robot = std::make_shared<const RobotModel>(load_urdf_string(kArm));
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.15, 0.15), r(0.005, 0.04);
  std::vector<CollisionSphere> spheres;
  for (const char* link : {"base", "upper", "fore", "tool"})
    for (int k = 0; k < 30; ++k) spheres.push_back({robot->link_index(link), Vec3(u(rng), u(rng), u(rng)), r(rng)});
  const auto collision = std::make_shared<const CollisionModel>(*robot, spheres);
  const VecX theta = (VecX(2) << 0.3, -0.4).finished();
  RobotData d(*robot);
  forward_kinematics(*robot, d, theta);
  const int tool = robot->link_index("tool"), fore = robot->link_index("fore");
  for (double spread : {0.1, 0.4, 2.0})
    for (const Vec3& centre : {Vec3(0.3, 0.0, 0.1), Vec3(1.5, 1.0, 0.0)}) {
      const int n = 60;
      VecX x(3 * n);
      for (int k = 0; k < n; ++k) x.segment<3>(3 * k) = centre + spread * Vec3(u(rng), u(rng), u(rng));
      const VecXi nodes = VecXi::LinSpaced(n - 1, 1, n - 1);  // node 0 left out
      const ClearanceBarrier b(robot, collision, nodes, n, {tool}, Barrier{1e4, 0.005, 0.0025});
      double best = 1e300;
      int best_node = -1, best_link = -1;
      for (Index k = 0; k < nodes.size(); ++k)
        for (const auto& s : spheres) {
          if (s.link == tool || s.link == fore) continue;
          const double g = (x.segment<3>(3 * nodes[k]) - point_position(d, s.link, s.center)).norm() - s.radius;
          if (g < best) {
            best = g;
            best_node = static_cast<int>(nodes[k]);
            best_link = s.link;
          }
        }
      const Clearance c = b.clearance(x, theta);
      EXPECT_NEAR(c.distance, best, 1e-15) << "spread " << spread;
      EXPECT_EQ(c.node, best_node);
      EXPECT_EQ(c.link, best_link);
    }
}

TEST(ClearanceBarrier, BadInputIsNamed) {
  const Fixture f;
  VecXi bad = f.nodes;
  bad[0] = 999;
  EXPECT_THROW(ClearanceBarrier(f.robot, f.collision, bad, f.x.size() / 3, {}), std::invalid_argument);
  EXPECT_THROW(ClearanceBarrier(f.robot, f.collision, f.nodes, f.x.size() / 3, {42}), std::invalid_argument);
  EXPECT_THROW(ClearanceBarrier(f.robot, nullptr, f.nodes, f.x.size() / 3, {}), std::invalid_argument);
  const ClearanceBarrier b = f.barrier(true);
  EXPECT_THROW(b.value(VecX::Zero(5), f.theta), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
