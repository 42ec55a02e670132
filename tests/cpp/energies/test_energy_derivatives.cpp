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

// d(dE/dx)/dp of a term with one parameter p, by central differences of its gradient.
template <class Term, class Set>
VecX fd_parameter_gradient(Term& term, Set set, double p, double h, const VecX& x) {
  set(term, p + h);
  const VecX gp = testing::energy_gradient(term, x);
  set(term, p - h);
  const VecX gm = testing::energy_gradient(term, x);
  set(term, p);
  return (gp - gm) / (2 * h);
}

TEST(NeoHookeanEnergy, LameGradientsAreTheParameterDerivativesOfTheGradient) {
  auto mesh = small_box();
  const Material m{50e3, 0.3, 40};
  NeoHookeanEnergy E(mesh, m);
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.002, 4);
  VecX g_mu = VecX::Zero(x.size()), g_lambda = VecX::Zero(x.size());
  E.add_lame_gradients(x, g_mu, g_lambda);
  ASSERT_GT(g_mu.norm(), 0.0);
  ASSERT_GT(g_lambda.norm(), 0.0);
  // the energy is linear in (mu, lambda): the parts add up to the gradient
  EXPECT_LT(testing::relative_error(m.mu() * g_mu + m.lame_lambda() * g_lambda, testing::energy_gradient(E, x)), 1e-12);
  // and through mu(E, nu), lambda(E, nu): the derivatives in E and nu of the real gradient
  auto set_E = [&](NeoHookeanEnergy& t, double v) { t.set_material(Material{v, m.poisson_ratio, m.density}); };
  auto set_nu = [&](NeoHookeanEnergy& t, double v) { t.set_material(Material{m.youngs_modulus, v, m.density}); };
  const VecX dE = fd_parameter_gradient(E, set_E, m.youngs_modulus, 1e-3 * m.youngs_modulus, x);
  const VecX dnu = fd_parameter_gradient(E, set_nu, m.poisson_ratio, 1e-5, x);
  const double dmu_dE = 1.0 / (2.0 * (1.0 + m.poisson_ratio));
  const double dlambda_dE = m.poisson_ratio / ((1.0 + m.poisson_ratio) * (1.0 - 2.0 * m.poisson_ratio));
  EXPECT_LT(testing::relative_error(dmu_dE * g_mu + dlambda_dE * g_lambda, dE), 1e-8);
  EXPECT_LT(testing::relative_error(m.dmu_dnu() * g_mu + m.dlambda_dnu() * g_lambda, dnu), 1e-7);
  // a new material changes the Hessian's revision; the density alone does not
  const auto revision = E.hessian_revision();
  E.set_material(Material{m.youngs_modulus, m.poisson_ratio, 80.0});
  EXPECT_EQ(E.hessian_revision(), revision);
  E.set_material(Material{2 * m.youngs_modulus, m.poisson_ratio, 80.0});
  EXPECT_NE(E.hessian_revision(), revision);
  EXPECT_THROW(E.set_material(Material{m.youngs_modulus, 0.5, 40}), std::invalid_argument);
}

TEST(GravityEnergy, DensityGradientIsTheDerivativeOfTheGradient) {
  auto mesh = small_box();
  GravityEnergy E(*mesh, 40.0, Vec3(0.5, 0, -9.81));
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.002, 3);
  auto set = [](GravityEnergy& t, double rho) { t.set_density(rho); };
  const VecX fd = fd_parameter_gradient(E, set, 40.0, 1.0, x);
  ASSERT_GT(fd.norm(), 0.0);
  EXPECT_LT(testing::relative_error(E.density_gradient(), fd), 1e-12);
  EXPECT_NEAR(E.nodal_volumes().sum(), mesh->total_volume(), 1e-18);
  E.set_density(0.0);  // weightless: the derivative is still the weight per unit density
  EXPECT_EQ(E.weight(), 0.0);
  EXPECT_LT(testing::relative_error(E.density_gradient(), fd), 1e-12);
  EXPECT_THROW(E.set_density(-1.0), std::invalid_argument);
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
  // the gradient per unit stiffness
  auto set = [](AnchorSprings& t, double K) { t.set_stiffness(K); };
  const VecX fd = fd_parameter_gradient(E, set, 250.0, 1.0, x);
  ASSERT_GT(fd.norm(), 0.0);
  EXPECT_LT(testing::relative_error(E.stiffness_gradient(x), fd), 1e-10);
  MatX3 nan_targets = targets;
  nan_targets(1, 2) = std::nan("");
  EXPECT_THROW(E.set_targets(nan_targets), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
