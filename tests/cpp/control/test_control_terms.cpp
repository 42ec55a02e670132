// Control terms and the grip coupling against finite differences (the Python suite repeats
// these on the full YuMi scene).
#include <pliant/control/barrier.hpp>
#include <pliant/control/centerline_target.hpp>
#include <pliant/control/grip_coupling.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/kinematics/urdf_loader.hpp>
#include <pliant/mesh/generators.hpp>

#include <gtest/gtest.h>

#include <random>

namespace pliant {
namespace {

TEST(Barrier, IsC2AndMatchesItsDerivatives) {
  const Barrier b{5.0, 0.1, 0.03};
  const double h = 1e-7;
  for (double g : {0.2, 0.1, 0.09, 0.07, 0.05, 0.0, -0.1}) {
    EXPECT_NEAR(b.derivative(g), (b.value(g + h) - b.value(g - h)) / (2 * h), 1e-6) << g;
    EXPECT_NEAR(b.second_derivative(g), (b.derivative(g + h) - b.derivative(g - h)) / (2 * h), 1e-5) << g;
  }
  for (double knot : {0.1, 0.07}) {  // activation, end of the cubic part
    EXPECT_NEAR(b.value(knot - 1e-10), b.value(knot + 1e-10), 1e-9);
    EXPECT_NEAR(b.derivative(knot - 1e-10), b.derivative(knot + 1e-10), 1e-8);
    EXPECT_NEAR(b.second_derivative(knot - 1e-10), b.second_derivative(knot + 1e-10), 1e-7);
  }
  EXPECT_EQ(b.value(0.5), 0.0);
}

TEST(GripCoupling, ForceThetaJacobianMatchesFiniteDifferences) {
  const auto robot = std::make_shared<const RobotModel>(load_urdf_string(R"(<robot name="arm">
    <link name="base"/><link name="a"/><link name="hand"/>
    <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
      <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
    <joint name="j2" type="revolute"><parent link="a"/><child link="hand"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
      <limit lower="-3" upper="3" velocity="1" effort="1"/></joint></robot>)"));
  const TetMesh mesh = make_box(Vec3(0.1, 0.02, 0.02), {4, 1, 1}, Vec3(0.35, 0, 0));
  GripCoupling grips(robot, mesh.num_nodes(), 250.0);
  VecXi nodes(4);
  nodes << 0, 1, 2, 3;
  VecX theta0(2);
  theta0 << 0.1, -0.2;
  grips.add_grip("hand", robot->link_index("hand"), nodes, mesh.rest_positions().topRows(4), theta0);
  auto springs = grips.springs();
  VecX theta(2);
  theta << 0.4, 0.3;
  grips.set_theta(theta);
  const VecX x = flatten(mesh.rest_positions());
  const MatX D = grips.force_theta_jacobian();
  const double h = 1e-6;
  for (int k = 0; k < 2; ++k) {
    VecX tp = theta, tm = theta;
    tp[k] += h;
    tm[k] -= h;
    VecX gp = VecX::Zero(x.size()), gm = VecX::Zero(x.size());
    grips.set_theta(tp);
    springs->add_gradient(x, gp);
    grips.set_theta(tm);
    springs->add_gradient(x, gm);
    // F = -dE/dx, so dF/dtheta = -(dgrad/dtheta)
    EXPECT_LT((D.col(k) + (gp - gm) / (2 * h)).cwiseAbs().maxCoeff(), 1e-6);
  }
  // at theta0 the targets are the nodes' rest positions
  grips.set_theta(theta0);
  EXPECT_LT((grips.targets() - mesh.rest_positions().topRows(4)).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_THROW(grips.add_grip("late", 0, nodes, mesh.rest_positions().topRows(4), theta0), std::logic_error);
}

TEST(CenterlineTarget, LayersAndArcLengthResampling) {
  const TetMesh bar = make_box(Vec3(0.3, 0.03, 0.03), {10, 2, 2});
  CenterlineTarget c(bar, Vec3::UnitX(), 11);
  EXPECT_NEAR(c.spacing(), 0.03, 1e-15);
  // stations sit on the node layers: rest centres on the axis
  EXPECT_LT(c.rest_centers().rightCols<2>().cwiseAbs().maxCoeff(), 1e-15);
  // a straight curve twice the bar's length, centred: samples at the station spacing about its middle
  MatX3 line(2, 3);
  line << -0.3, 0.0, 0.1, 0.3, 0.0, 0.1;
  c.set_curve(line);
  for (int k = 0; k < 11; ++k) {
    EXPECT_NEAR(c.station_targets()(k, 0), -0.15 + 0.03 * k, 1e-12);
    EXPECT_NEAR(c.station_targets()(k, 2), 0.1, 1e-15);
  }
  const VecX x = flatten(bar.rest_positions());
  EXPECT_NEAR(c.value(x, VecX()), 0.5 * 11 * 0.01, 1e-12);
  EXPECT_THROW(c.set_curve(MatX3::Zero(1, 3)), std::invalid_argument);
}

TEST(NodeTargets, GradientAndResiduals) {
  NodeTargets t(10, (VecXi(2) << 3, 7).finished(), (MatX3(2, 3) << 1, 2, 3, 4, 5, 6).finished(), 2.0);
  std::mt19937 rng(1);
  std::normal_distribution<double> n;
  VecX x(30);
  for (auto& v : x) v = n(rng);
  VecX gx = VecX::Zero(30), gt = VecX::Zero(0);
  t.add_gradient(x, VecX(), gx, gt);
  const double h = 1e-6;
  for (int i = 0; i < 30; ++i) {
    VecX xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    EXPECT_NEAR(gx[i], (t.value(xp, VecX()) - t.value(xm, VecX())) / (2 * h), 1e-6);
  }
  VecX r(t.num_residuals());
  t.residuals(x, VecX(), r);
  EXPECT_NEAR(0.5 * r.squaredNorm(), t.value(x, VecX()), 1e-12);
}

}  // namespace
}  // namespace pliant
