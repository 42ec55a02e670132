// Every control objective term against central differences, at points where it is active: the
// value and the checked derivative are asserted non-zero first, and every component is compared.
#include "common/derivative_checks.hpp"
#include "control/two_arm_bar.hpp"

#include <pliant/control/centerline_target.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/smoothness.hpp>

#include <Eigen/Eigenvalues>
#include <random>

namespace pliant {
namespace {

using testing::bar_scene;
using testing::expect_residuals_match;
using testing::expect_term_gradient_matches_fd;
using testing::fd_gradient;
using testing::fd_jacobian;
using testing::relative_error;
using testing::term_theta_gradient;
using testing::term_theta_hessian;

// the bar lifted and tilted into an arch: a deformed equilibrium, not the rest state
struct BentBar {
  std::shared_ptr<ShapeScene> scene = bar_scene();
  VecX theta = (VecX(4) << 0.1, 0.2, 0.05, -0.2).finished();
  VecX x;
  BentBar() {
    EXPECT_TRUE(scene->solve(theta).converged());
    x = scene->positions();
  }
};

MatX random_matrix(Index rows, Index cols, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n;
  MatX S(rows, cols);
  for (Index i = 0; i < S.size(); ++i) S.data()[i] = n(rng);
  return S;
}

TEST(ObjectiveDerivatives, NodeTargets) {
  const BentBar b;
  const VecXi nodes = (VecXi(3) << 5, 40, 101).finished();
  MatX3 targets(3, 3);
  for (int k = 0; k < 3; ++k) targets.row(k) = b.x.segment<3>(3 * nodes[k]).transpose() + Eigen::RowVector3d(0.01, -0.02, 0.005 * k);
  const NodeTargets t(b.scene->mesh().num_nodes(), nodes, targets, 2.0);
  expect_term_gradient_matches_fd(t, b.x, b.theta, 1e-6, 1e-7);
  expect_residuals_match(t, b.x, b.theta, random_matrix(b.x.size(), 4, 1), 1e-6, 1e-7);
}

TEST(ObjectiveDerivatives, CenterlineTarget) {
  const BentBar b;
  CenterlineTarget t(b.scene->mesh(), Vec3::UnitY(), 9, 3.0);
  MatX3 curve(3, 3);
  curve << 0.3, 0.16, 0.3, 0.31, 0.0, 0.34, 0.29, -0.16, 0.31;
  t.set_curve(curve);
  expect_term_gradient_matches_fd(t, b.x, b.theta, 1e-6, 1e-7);
  expect_residuals_match(t, b.x, b.theta, random_matrix(b.x.size(), 4, 2), 1e-6, 1e-7);
}

TEST(ObjectiveDerivatives, JointLimitBarrierGradientAndExactHessian) {
  const BentBar b;
  const JointLimitBarrier t(b.scene->robot().lower_limits(), b.scene->robot().upper_limits(), Barrier{10.0, 0.1, 0.03});
  // joint 0 near its upper limit (quadratic part), 1 near its lower (quadratic), 2 within the
  // cubic start near its lower, 3 free: each branch of the barrier, on both sides
  VecX theta(4);
  theta << 0.95, -2.98, -0.92, 0.5;
  const VecX margins = t.margins(theta);
  EXPECT_NEAR(margins[0], 0.05, 1e-12);
  EXPECT_NEAR(margins[2], 0.08, 1e-12);
  expect_term_gradient_matches_fd(t, b.x, theta, 1e-6, 1e-7);
  const VecX g = term_theta_gradient(t, b.x, theta);
  EXPECT_GT(g[0], 0.0);  // pushes joint 0 down, away from its upper limit
  EXPECT_LT(g[1], 0.0);
  EXPECT_LT(g[2], 0.0);
  EXPECT_EQ(g[3], 0.0);
  // theta-linear constraints: the Hessian is exact, not an approximation
  const MatX H = term_theta_hessian(t, theta);
  ASSERT_GT(H.diagonal().head<3>().minCoeff(), 0.0);
  const MatX fd = fd_jacobian([&](const VecX& q) { return term_theta_gradient(t, b.x, q); }, theta, 1e-6);
  EXPECT_LT(relative_error(H, fd), 1e-7) << "H\n" << H << "\nfd\n" << fd;
}

TEST(ObjectiveDerivatives, SmoothnessGradientAndExactHessian) {
  const BentBar b;
  const Smoothness t(VecX::Zero(4), 3.0);
  expect_term_gradient_matches_fd(t, b.x, b.theta, 1e-6, 1e-7);
  const MatX fd = fd_jacobian([&](const VecX& q) { return term_theta_gradient(t, b.x, q); }, b.theta, 1e-6);
  EXPECT_LT(relative_error(term_theta_hessian(t, b.theta), fd), 1e-7);
}

// the bent bar's hands, one sphere each, 0.05 m of activation: the pair is on the barrier
struct HandsBarrier {
  const BentBar b;
  const std::shared_ptr<const RobotModel> robot = b.scene->robot_ptr();
  const std::shared_ptr<const CollisionModel> spheres = testing::hand_spheres(*robot);
  const Barrier barrier{1e3, 0.05, 0.02};
  CollisionBarrier make() const { return CollisionBarrier(robot, spheres, barrier); }
};

TEST(ObjectiveDerivatives, CollisionBarrierGradientAndGaussNewtonHessian) {
  const HandsBarrier h;
  const BentBar& b = h.b;
  const auto& spheres = h.spheres;
  const Barrier& barrier = h.barrier;
  const CollisionBarrier t = h.make();
  ASSERT_EQ(spheres->num_pairs(), 1);
  const double d = t.distances(b.theta)[0];
  ASSERT_GT(d, 0.0);
  ASSERT_LT(d, barrier.activation - barrier.smoothing);  // on the quadratic part
  expect_term_gradient_matches_fd(t, b.x, b.theta, 1e-6, 1e-6);
  // every joint moves the pair: all four components are compared non-zero
  const VecX g = term_theta_gradient(t, b.x, b.theta);
  EXPECT_GT(g.cwiseAbs().minCoeff(), 1e-3 * g.cwiseAbs().maxCoeff()) << g.transpose();

  // The theta-Hessian is Gauss-Newton, b''(d) grad d grad d^T, leaving out b'(d) hess d. Witness
  // both parts by differences of the distance alone (its gradient and Hessian by central
  // differences of d(theta)), then the whole by differences of the term's gradient.
  auto distance = [&](const VecX& q) { return t.distances(q)[0]; };
  auto distance_gradient = [&](const VecX& q) { return fd_gradient(distance, q, 1e-6); };
  const VecX grad_d = distance_gradient(b.theta);
  const MatX hess_d = fd_jacobian(distance_gradient, b.theta, 1e-4);
  const MatX H = term_theta_hessian(t, b.theta);
  ASSERT_GT(H.norm(), 0.0);
  const MatX gauss_newton = barrier.second_derivative(d) * grad_d * grad_d.transpose();
  EXPECT_LT(relative_error(H, gauss_newton), 1e-6) << "H\n" << H << "\ngn\n" << gauss_newton;
  const MatX full = fd_jacobian([&](const VecX& q) { return term_theta_gradient(t, b.x, q); }, b.theta, 1e-6);
  const MatX H_exact = H + barrier.derivative(d) * hess_d;
  EXPECT_LT(relative_error(H_exact, full), 1e-4) << "H + b' hess d\n" << H_exact << "\nfd\n" << full;
  // and it is positive semi-definite, as the optimizers need
  EXPECT_GE(Eigen::SelfAdjointEigenSolver<MatX>(H).eigenvalues().minCoeff(), -1e-9 * H.norm());
}

TEST(ObjectiveDerivatives, CollisionBarrierKeepsNothingStaleBetweenJointAngles) {
  // what it keeps for the last joint angles: asked in any order, at any angles (distances() at
  // others in between), the same bits as a term asked once there
  const HandsBarrier h;
  const BentBar& b = h.b;
  const CollisionBarrier kept = h.make();
  const VecX near = b.theta, nearer = b.theta + VecX::Constant(4, 0.01), far = VecX::Constant(4, -0.4);
  ASSERT_GT(kept.distances(far)[0], h.barrier.activation);  // inactive there
  for (const VecX& q : {near, nearer, near, far, nearer, nearer, near}) {
    const CollisionBarrier fresh = h.make();
    (void)kept.distances(far);
    const double v = kept.value(b.x, q);
    (void)kept.distances(far);  // the kinematics elsewhere between the pairs and their gradients
    const VecX g = term_theta_gradient(kept, b.x, q);
    const MatX H = term_theta_hessian(kept, q);
    EXPECT_EQ(kept.value(b.x, q), v);
    EXPECT_EQ(v, fresh.value(b.x, q));
    EXPECT_EQ(g, term_theta_gradient(fresh, b.x, q));
    EXPECT_EQ(H, term_theta_hessian(h.make(), q));
    EXPECT_EQ(q == far, v == 0.0);
  }
}

}  // namespace
}  // namespace pliant
