// Control terms and the grip coupling against finite differences (the Python suite repeats
// these on the full YuMi scene).
#include <pliant/control/barrier.hpp>
#include <pliant/control/centerline_target.hpp>
#include <pliant/control/grip_coupling.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/kinematics/urdf_loader.hpp>
#include <pliant/mesh/generators.hpp>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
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
  // stations sit on the node layers: rest centres on the axis, at the layers
  EXPECT_LT(c.rest_centers().rightCols<2>().cwiseAbs().maxCoeff(), 1e-15);
  for (int k = 0; k < 11; ++k) EXPECT_NEAR(c.rest_arc_lengths()[k], 0.03 * k, 1e-14);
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

// A bar's mesh with its interior nodes shifted along the bar by up to +-0.5 mm: no node layers
// lie at the stations any more. The cross-section of a straight bar is the same whatever its
// mesh, so the rest centres stay on the bar's axis.
TetMesh jittered_bar(unsigned seed) {
  const TetMesh bar = make_box(Vec3(0.3, 0.03, 0.03), {10, 2, 2});
  MatX3 X = bar.rest_positions();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-5e-4, 5e-4);
  for (Index i = 0; i < X.rows(); ++i)
    if (std::abs(X(i, 0)) < 0.15 - 1e-9) X(i, 0) += u(rng);
  return TetMesh(X, bar.tets());
}

TEST(CenterlineTarget, AnyStationCountOnAJitteredBarHasItsRestCentresOnTheAxis) {
  const TetMesh bar = jittered_bar(3);
  const VecX x = flatten(bar.rest_positions());
  MatX3 axis(2, 3);
  axis << -0.15, 0.0, 0.0, 0.15, 0.0, 0.0;
  for (int stations : {2, 5, 11, 13, 28}) {
    SCOPED_TRACE(stations);
    CenterlineTarget c(bar, Vec3::UnitX(), stations);
    EXPECT_LT(c.rest_centers().rightCols<2>().cwiseAbs().maxCoeff(), 1e-12);
    for (int k = 0; k < stations; ++k) {
      EXPECT_NEAR(c.rest_centers()(k, 0), -0.15 + k * 0.3 / (stations - 1), 1e-12);
      EXPECT_NEAR(c.rest_arc_lengths()[k], k * 0.3 / (stations - 1), 1e-12);
    }
    // the rest shape against its own centre-line: the paper's error figure is 0 (< 0.1 mm asked)
    c.set_curve(axis);
    std::vector<double> distances;
    c.target_distances(x, distances);
    EXPECT_LT(*std::max_element(distances.begin(), distances.end()), 1e-12);
  }
}

TEST(CenterlineTarget, CentresAreMaterialPointsCarriedByAffineMotion) {
  const TetMesh bar = jittered_bar(4);
  CenterlineTarget c(bar, Vec3(1.0, 0.0, 0.0), 13);
  // x = A X + b: each centre is a fixed combination of nodes with weights summing to 1
  Mat3 A;
  A << 0.9, 0.1, 0.0, -0.2, 1.1, 0.05, 0.0, 0.3, 0.8;
  const Vec3 b(0.01, -0.02, 0.4);
  const MatX3 moved = (bar.rest_positions() * A.transpose()).rowwise() + b.transpose();
  const MatX3 expected = (c.rest_centers() * A.transpose()).rowwise() + b.transpose();
  EXPECT_LT((c.centers(flatten(moved)) - expected).cwiseAbs().maxCoeff(), 1e-14);
}

TEST(CenterlineTarget, ACrossSectionIsTheAreaCentroidNotTheNodeAverage) {
  // a bar whose cross-section is an L (a 3 x 3 grid of cells with the top-right 2 x 2 removed):
  // area centroid and node average differ, so only a section average gets the centre right
  const TetMesh box = make_box(Vec3(0.3, 0.03, 0.03), {6, 3, 3}, Vec3(0.0, 0.015, 0.015));
  std::vector<Eigen::Matrix<Index, 1, 4>> kept;
  for (Index e = 0; e < box.num_tets(); ++e) {
    Vec3 centroid = Vec3::Zero();
    for (int c = 0; c < 4; ++c) centroid += 0.25 * box.rest_positions().row(box.tets()(e, c)).transpose();
    if (!(centroid.y() > 0.01 && centroid.z() > 0.01)) kept.push_back(box.tets().row(e));
  }
  // renumber the nodes the kept tets use
  std::vector<Index> index(static_cast<size_t>(box.num_nodes()), -1);
  std::vector<Index> used;
  MatX4i tets(static_cast<Index>(kept.size()), 4);
  for (size_t e = 0; e < kept.size(); ++e)
    for (int c = 0; c < 4; ++c) {
      Index& i = index[static_cast<size_t>(kept[e][c])];
      if (i < 0) {
        i = static_cast<Index>(used.size());
        used.push_back(kept[e][c]);
      }
      tets(static_cast<Index>(e), c) = i;
    }
  MatX3 X(static_cast<Index>(used.size()), 3);
  for (size_t i = 0; i < used.size(); ++i) X.row(static_cast<Index>(i)) = box.rest_positions().row(used[i]);
  const TetMesh ell(X, tets);
  CenterlineTarget c(ell, Vec3::UnitX(), 7);
  // five 1 cm squares: centroids (0.5, 0.5), (1.5, 0.5), (2.5, 0.5), (0.5, 1.5), (0.5, 2.5) cm
  const double expected = 0.01 * (0.5 + 1.5 + 2.5 + 0.5 + 0.5) / 5.0;
  for (int k = 0; k < 7; ++k) {
    EXPECT_NEAR(c.rest_centers()(k, 1), expected, 1e-12) << k;
    EXPECT_NEAR(c.rest_centers()(k, 2), expected, 1e-12) << k;
  }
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
