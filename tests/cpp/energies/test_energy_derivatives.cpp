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
  MatX G_mu = MatX::Zero(x.size(), 1), G_lambda = MatX::Zero(x.size(), 1);
  E.add_lame_gradients(x, G_mu, G_lambda);
  const VecX g_mu = G_mu.col(0), g_lambda = G_lambda.col(0);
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

// The small box's two cells as two regions: x < 0 soft, x >= 0 stiff.
std::shared_ptr<const TetMesh> two_region_box() {
  const TetMesh one = make_box(Vec3(0.04, 0.02, 0.02), {2, 1, 1});
  VecXi regions(one.num_tets());
  for (Index e = 0; e < one.num_tets(); ++e) {
    double cx = 0.0;
    for (int a = 0; a < 4; ++a) cx += one.rest_positions()(one.tets()(e, a), 0) / 4.0;
    regions[e] = cx < 0.0 ? 0 : 1;
  }
  return std::make_shared<const TetMesh>(one.rest_positions(), one.tets(), regions,
                                         std::vector<std::string>{"soft", "stiff"});
}

TEST(NeoHookeanEnergy, EachRegionHasItsMaterial) {
  auto mesh = two_region_box();
  ASSERT_EQ(mesh->num_regions(), 2);
  const std::vector<Material> materials{Material{20e3, 0.25, 30}, Material{80e3, 0.4, 60}};
  NeoHookeanEnergy E(mesh, materials);
  const VecX x = perturbed(flatten(mesh->rest_positions()), 0.002, 7);
  EXPECT_LT(gradient_fd_error(E, x, 1e-8), 1e-6);
  // the energy is the sum of each region's elements under its own material
  double expected = 0.0;
  for (size_t r = 0; r < 2; ++r) {
    NeoHookeanEnergy whole(mesh, materials[r]);
    for (Index e = 0; e < mesh->num_tets(); ++e)
      if (mesh->element_regions()[e] == static_cast<Index>(r)) expected += whole.element_energy(e, x, nullptr, nullptr, false);
  }
  EXPECT_NEAR(E.value(x), expected, 1e-12 * std::abs(expected));
  // per-region Lame gradients: the derivative of the gradient in each region's E alone
  MatX g_mu = MatX::Zero(x.size(), 2), g_lambda = MatX::Zero(x.size(), 2);
  E.add_lame_gradients(x, g_mu, g_lambda);
  for (size_t r = 0; r < 2; ++r) {
    SCOPED_TRACE(mesh->region_names()[r]);
    const Material m = materials[r];
    auto set_E = [&](NeoHookeanEnergy& t, double v) {
      std::vector<Material> changed = materials;
      changed[r].youngs_modulus = v;
      t.set_materials(changed);
    };
    const VecX dE = fd_parameter_gradient(E, set_E, m.youngs_modulus, 1e-3 * m.youngs_modulus, x);
    ASSERT_GT(dE.norm(), 0.0);
    const VecX analytic = (m.mu() / m.youngs_modulus) * g_mu.col(static_cast<Index>(r)) +
                          (m.lame_lambda() / m.youngs_modulus) * g_lambda.col(static_cast<Index>(r));
    EXPECT_LT(testing::relative_error(analytic, dE), 1e-8);
  }
  EXPECT_THROW(E.set_materials({materials[0]}), std::invalid_argument);
  EXPECT_THROW(NeoHookeanEnergy(mesh, std::vector<Material>{materials[0]}), std::invalid_argument);
}

TEST(TetMesh, RegionLabelsAreValidated) {
  const TetMesh one = make_box(Vec3(0.04, 0.02, 0.02), {2, 1, 1});
  const VecXi zeros = VecXi::Zero(one.num_tets());
  EXPECT_EQ(one.num_regions(), 1);
  EXPECT_TRUE(one.region_names().empty());
  EXPECT_EQ(one.element_regions(), zeros);
  using Names = std::vector<std::string>;
  auto make = [&](const VecXi& r, const Names& n) { return TetMesh(one.rest_positions(), one.tets(), r, n); };
  EXPECT_EQ(make(zeros, {"foam"}).num_regions(), 1);
  EXPECT_THROW(make(zeros, {"a", "b"}), std::invalid_argument);    // region b has no element
  EXPECT_THROW(make(zeros.head(3), {"a"}), std::invalid_argument);  // one label per element
  VecXi outside = zeros;
  outside[2] = 5;
  EXPECT_THROW(make(outside, {"a"}), std::invalid_argument);
  EXPECT_THROW(make(zeros, {}), std::invalid_argument);
  EXPECT_THROW(make(zeros, {"two words"}), std::invalid_argument);
  VecXi halves = zeros;
  halves.tail(3).setOnes();
  EXPECT_THROW(make(halves, {"a", "a"}), std::invalid_argument);
  EXPECT_EQ(make(halves, {"a", "b"}).num_regions(), 2);
}

TEST(GravityEnergy, EachRegionHasItsDensity) {
  auto mesh = two_region_box();
  GravityEnergy E(*mesh, std::vector<double>{30.0, 60.0}, Vec3(0, 0, -9.81));
  double expected = 0.0;
  for (Index e = 0; e < mesh->num_tets(); ++e)
    expected += (mesh->element_regions()[e] == 0 ? 30.0 : 60.0) * mesh->rest_volumes()[e];
  EXPECT_NEAR(E.nodal_masses().sum(), expected, 1e-15);
  const VecX x = flatten(mesh->rest_positions());
  for (Index r = 0; r < 2; ++r) {
    auto set = [&](GravityEnergy& t, double rho) {
      std::vector<double> d{30.0, 60.0};
      d[static_cast<size_t>(r)] = rho;
      t.set_densities(d);
    };
    const VecX fd = fd_parameter_gradient(E, set, r == 0 ? 30.0 : 60.0, 1.0, x);
    ASSERT_GT(fd.norm(), 0.0);
    EXPECT_LT(testing::relative_error(E.density_gradient(r), fd), 1e-12);
  }
  EXPECT_LT(testing::relative_error(E.density_gradient(0) + E.density_gradient(1),
                                    GravityEnergy(TetMesh(mesh->rest_positions(), mesh->tets()), 1.0, Vec3(0, 0, -9.81))
                                        .density_gradient()),
            1e-14);
  EXPECT_THROW(E.set_densities({1.0}), std::invalid_argument);
  EXPECT_THROW(E.density_gradient(2), std::out_of_range);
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
