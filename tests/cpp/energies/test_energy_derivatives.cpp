// Every energy term: gradient and Hessian against finite differences on random deformed states.
#include "common/derivative_checks.hpp"

#include <pliant/energies/anchor_springs.hpp>
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/common/parallel.hpp>
#include <pliant/linalg/block_assembler.hpp>
#include <pliant/mesh/generators.hpp>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

namespace pliant {
namespace {

using testing::gradient_fd_error;
using testing::hessian_fd_error;
using testing::perturbed;

std::shared_ptr<const TetMesh> small_box() {
  return std::make_shared<const TetMesh>(make_box(Vec3(0.04, 0.02, 0.02), {2, 1, 1}));
}

TEST(NeoHookeanEnergy, DerivativesMatchFiniteDifferences) {
  auto mesh = small_box();
  NeoHookeanEnergy E(mesh, Material{50e3, 0.3, 40});
  const VecX X = flatten(mesh->rest_positions());
  for (unsigned seed = 0; seed < 5; ++seed) {
    const VecX x = perturbed(X, 0.002, seed);  // 20% of the cell size
    ASSERT_TRUE(E.is_admissible(x, nullptr));
    EXPECT_LT(gradient_fd_error(E, x, 1e-8), 1e-6) << "seed " << seed;
    EXPECT_LT(hessian_fd_error(E, x, 1e-8), 1e-6) << "seed " << seed;
  }
}

TEST(NeoHookeanEnergy, ElementLoopsGiveTheSameBitsOnAnyNumberOfThreads) {
  // large enough for the loops to run in parallel blocks
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.32, 0.03, 0.03), {40, 6, 6}));
  ASSERT_GE(mesh->num_tets(), 2 * kMinParallelElements);
  NeoHookeanEnergy E(mesh, Material{50e3, 0.3, 40});
  const VecX x = perturbed(Eigen::Map<const VecX>(mesh->rest_positions().transpose().eval().data(), 3 * mesh->num_nodes()),
                           2e-4, 5);
  BlockAssembler H(mesh->num_nodes());
  E.declare_pattern(H);
  H.finalize();
  E.bind(H);
  const int saved = element_threads();
  auto evaluate = [&](int threads) {
    set_element_threads(threads);
    VecX g = VecX::Zero(x.size());
    E.add_gradient(x, g);
    H.set_zero();
    E.add_hessian(x, H, false);
    std::vector<double> h(H.matrix().valuePtr(), H.matrix().valuePtr() + H.matrix().nonZeros());
    return std::make_tuple(E.value(x), g, h);
  };
  const auto [v1, g1, h1] = evaluate(1);
  const auto [v3, g3, h3] = evaluate(3);
  set_element_threads(saved);
  EXPECT_EQ(v1, v3);
  EXPECT_EQ(g1, g3);
  EXPECT_EQ(h1, h3);
  EXPECT_GT(v1, 0.0);
  // an inverted element anywhere still makes the energy infinite and the gradient NaN
  VecX bad = x;
  const Index last = mesh->num_tets() - 1;
  bad.segment<3>(3 * mesh->tets()(last, 0)) = bad.segment<3>(3 * mesh->tets()(last, 1));
  EXPECT_TRUE(std::isinf(E.value(bad)));
  VecX gb = VecX::Zero(x.size());
  E.add_gradient(bad, gb);
  EXPECT_TRUE(gb.array().isNaN().all());
  EXPECT_THROW(set_element_threads(0), std::invalid_argument);
}

TEST(NeoHookeanEnergy, ProjectedHessianIsPsdAndExactWhereAlreadyPsd) {
  auto mesh = small_box();
  NeoHookeanEnergy E(mesh, Material{50e3, 0.45, 40});
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.004, 7);
  ASSERT_TRUE(E.is_admissible(x, nullptr));
  BlockAssembler H(mesh->num_nodes());
  E.declare_pattern(H);
  H.finalize();
  E.bind(H);
  H.set_zero();
  E.add_hessian(x, H, true);
  Eigen::SelfAdjointEigenSolver<MatX> eig(testing::dense_symmetric(H.matrix()));
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-9 * eig.eigenvalues().maxCoeff());
  // at rest every element tangent is positive semi-definite, so projection changes nothing
  const VecX X = flatten(mesh->rest_positions());
  H.set_zero();
  E.add_hessian(X, H, true);
  const MatX projected = testing::dense_symmetric(H.matrix());
  H.set_zero();
  E.add_hessian(X, H, false);
  EXPECT_LT(testing::relative_error(projected, testing::dense_symmetric(H.matrix())), 1e-12);
}

TEST(NeoHookeanEnergy, RigidMotionHasZeroEnergyAndForce) {
  auto mesh = small_box();
  NeoHookeanEnergy E(mesh, Material{50e3, 0.3, 40});
  const Eigen::Matrix3d R =
      Eigen::AngleAxisd(1.1, Vec3(0.3, -0.5, 0.8).normalized()).toRotationMatrix();
  const Vec3 t(0.3, -0.2, 1.5);
  VecX x(3 * mesh->num_nodes());
  for (Index i = 0; i < mesh->num_nodes(); ++i)
    x.segment<3>(3 * i) = R * mesh->rest_positions().row(i).transpose() + t;
  // scale: the energy of a 10% stretch of the whole box
  const double scale = 0.5 * 50e3 * 0.01 * mesh->total_volume();
  EXPECT_LT(std::abs(E.value(x)), 1e-12 * scale);
  const double force_scale = 50e3 * mesh->mean_edge_length() * mesh->mean_edge_length();
  EXPECT_LT(testing::energy_gradient(E, x).cwiseAbs().maxCoeff(), 1e-11 * force_scale);
}

TEST(NeoHookeanEnergy, InvertedElementIsNotAdmissibleAndNamed) {
  auto mesh = small_box();
  NeoHookeanEnergy E(mesh, Material{});
  VecX x = flatten(mesh->rest_positions());
  const Index v = mesh->tets()(3, 0);
  // push one node far through the element
  x.segment<3>(3 * v) += Vec3(0.05, 0.05, 0.05);
  std::string why;
  EXPECT_FALSE(E.is_admissible(x, &why));
  EXPECT_NE(why.find("is inverted"), std::string::npos) << why;
  EXPECT_TRUE(std::isinf(E.value(x)));
}

TEST(GravityEnergy, MassesAndDerivatives) {
  auto mesh = small_box();
  GravityEnergy E(*mesh, 40.0, Vec3(0, 0, -9.81));
  EXPECT_NEAR(E.nodal_masses().sum(), 40.0 * mesh->total_volume(), 1e-15);
  EXPECT_NEAR(E.weight(), 9.81 * 40.0 * mesh->total_volume(), 1e-14);
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.002, 3);
  EXPECT_LT(gradient_fd_error(E, x, 1e-6), 1e-8);
  // lifting the object by dz costs m g dz
  VecX up = x;
  for (Index i = 0; i < mesh->num_nodes(); ++i) up[3 * i + 2] += 0.1;
  EXPECT_NEAR(E.value(up) - E.value(x), 0.1 * E.weight(), 1e-12);
  EXPECT_THROW(GravityEnergy(*mesh, -1.0, Vec3(0, 0, -9.81)), std::invalid_argument);
}

TEST(AnchorSprings, DerivativesAndValidation) {
  auto mesh = small_box();
  VecXi nodes(3);
  nodes << 0, 5, 5;  // a node may be anchored twice
  MatX3 targets(3, 3);
  targets << 0.01, 0.0, 0.0, 0.0, 0.02, 0.01, -0.01, 0.0, 0.03;
  AnchorSprings E(mesh->num_nodes(), nodes, targets, 250.0);
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.002, 9);
  EXPECT_LT(gradient_fd_error(E, x, 1e-6), 1e-8);
  EXPECT_LT(hessian_fd_error(E, x, 1e-6), 1e-8);
  VecXi bad(1);
  bad << 99;
  EXPECT_THROW(AnchorSprings(mesh->num_nodes(), bad, targets.topRows(1), 1.0), std::out_of_range);
  EXPECT_THROW(AnchorSprings(mesh->num_nodes(), nodes, targets.topRows(2), 1.0), std::invalid_argument);
  EXPECT_THROW(AnchorSprings(mesh->num_nodes(), nodes, targets, 0.0), std::invalid_argument);
  MatX3 nan_targets = targets;
  nan_targets(1, 2) = std::nan("");
  EXPECT_THROW(E.set_targets(nan_targets), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
