// dx/dp for the model parameters (E, nu, rho, grip stiffness, grip offsets) against central
// differences of re-solved statics, and set_parameters against a scene built with those values.
#include "common/derivative_checks.hpp"
#include "control/two_arm_bar.hpp"

namespace pliant {
namespace {

using testing::bar_scene;
using testing::relative_error;

const VecX kBent = (VecX(4) << 0.1, 0.2, 0.05, -0.2).finished();

SceneParameters offset_parameters(const ShapeScene& scene) {
  SceneParameters p = scene.parameters();
  p.materials = {Material{42e3, 0.35, 55.0}};
  p.grip_offsets[0] = Vec3(0.002, -0.001, 0.003);
  p.grip_offsets[1] = Vec3(-0.001, 0.002, 0.0);
  return p;
}

TEST(ShapeScene, ParameterSensitivityMatchesCentralDifferencesOfStatics) {
  // a relative step of 1e-5 in rho changes the weight by 1e-5: the statics tolerance must be far
  // below that, or the perturbed solves stop where they start
  StaticsOptions tight;
  tight.relative_tolerance = 1e-9;
  auto scene = bar_scene(1.0, true, tight);
  ASSERT_TRUE(scene->set_parameters(offset_parameters(*scene)).converged());
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const VecX p = scene->parameters().to_vector();
  const MatX S = scene->parameter_sensitivity();
  const std::vector<std::string> names = scene->parameter_names();
  ASSERT_EQ(S.rows(), x.size());
  ASSERT_EQ(S.cols(), 10);
  ASSERT_EQ(names.size(), 10u);
  EXPECT_EQ(names[0], "youngs_modulus");
  EXPECT_EQ(names[9], "grip_offset_right_z");
  const MatX F = scene->finite_difference_parameter_sensitivity(1e-5);
  for (Index k = 0; k < S.cols(); ++k) {
    SCOPED_TRACE(names[static_cast<size_t>(k)]);
    // every parameter moves the bar: a check of zero against zero proves nothing
    ASSERT_GT(F.col(k).norm(), 0.0);
    EXPECT_LT(relative_error(S.col(k), F.col(k)), 1e-5) << S.col(k).norm() << " vs " << F.col(k).norm();
  }
  // the reference restores the parameters and the state exactly
  EXPECT_EQ(scene->parameters().to_vector(), p);
  EXPECT_EQ(scene->positions(), x);
  EXPECT_EQ(scene->theta(), kBent);
}

TEST(ShapeScene, ShapeDependsOnDensityAndModulusOnlyThroughTheirRatioWithStiffGrips) {
  // the reason calibration warns about E and rho together: scaling both (and K with them) leaves
  // the equilibrium where it is, so dx/dE E + dx/drho rho + dx/dK K = 0
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const MatX S = scene->parameter_sensitivity();
  const SceneParameters p = scene->parameters();
  const VecX along_scaling =
      S.col(0) * p.materials[0].youngs_modulus + S.col(2) * p.materials[0].density + S.col(3) * p.grip_stiffness;
  ASSERT_GT(S.col(0).norm() * p.materials[0].youngs_modulus, 1e-4);
  // exactly so at an exact equilibrium; here up to the statics residual (1e-6 of the weight)
  EXPECT_LT(along_scaling.norm(), 1e-5 * S.col(0).norm() * p.materials[0].youngs_modulus);
}

TEST(ShapeScene, SetParametersReachesTheEquilibriumOfASceneBuiltWithThem) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX before = scene->positions();
  SceneParameters p = offset_parameters(*scene);
  p.grip_stiffness = 2e4;
  const StaticsSummary s = scene->set_parameters(p);
  ASSERT_TRUE(s.converged()) << s.brief_report();
  EXPECT_EQ(scene->theta(), kBent);
  EXPECT_GT(max_node_distance(scene->positions(), before), 1e-3);  // the offsets alone move it by mm

  auto fresh = std::make_shared<ShapeScene>(scene->robot_ptr(), scene->mesh_ptr(), p.materials, scene->gravity(),
                                            p.grip_stiffness, scene->theta0());
  for (const Grip& g : scene->grips().grips()) fresh->add_grip(g.name, g.link, g.nodes);
  for (Index e = 0; e < 2; ++e) fresh->grips().set_offset(e, p.grip_offsets[static_cast<size_t>(e)]);
  ASSERT_TRUE(fresh->solve(kBent).converged());
  EXPECT_LT(max_node_distance(scene->positions(), fresh->positions()), 1e-8);
  // a twin has the same parameters, offsets included
  EXPECT_EQ(scene->twin()->parameters().to_vector(), p.to_vector());
  EXPECT_EQ(fresh->parameters().to_vector(), p.to_vector());
}

TEST(ShapeScene, AFailedParameterChangeRestoresTheParametersAndTheState) {
  auto scene = bar_scene();
  ASSERT_TRUE(scene->solve(kBent).converged());
  const VecX x = scene->positions();
  const VecX p = scene->parameters().to_vector();
  scene->set_interrupt([] { return true; });
  const StaticsSummary s = scene->set_parameters(offset_parameters(*scene));
  EXPECT_FALSE(s.converged());
  EXPECT_EQ(scene->parameters().to_vector(), p);
  EXPECT_EQ(scene->positions(), x);
  scene->set_interrupt({});
  // the scene still solves with the parameters it kept
  const StaticsSummary again = scene->solve(kBent);
  EXPECT_TRUE(again.converged());
  EXPECT_LT(max_node_distance(scene->positions(), x), 1e-9);

  SceneParameters bad = scene->parameters();
  bad.grip_offsets.pop_back();
  EXPECT_THROW(scene->set_parameters(bad), std::invalid_argument);
  bad = scene->parameters();
  bad.materials[0].poisson_ratio = 0.5;
  EXPECT_THROW(scene->set_parameters(bad), std::invalid_argument);
  bad = scene->parameters();
  bad.materials.push_back(Material{});  // the bar has one region
  EXPECT_THROW(scene->set_parameters(bad), std::invalid_argument);
  bad = scene->parameters();
  bad.grip_stiffness = -1.0;
  EXPECT_THROW(scene->set_parameters(bad), std::invalid_argument);
  bad = scene->parameters();
  bad.grip_offsets[1] = Vec3(0.0, std::nan(""), 0.0);
  EXPECT_THROW(scene->set_parameters(bad), std::invalid_argument);
  EXPECT_EQ(scene->parameters().to_vector(), p);
}

// The test bar with its middle third a second material (a stiffer insert, say).
std::shared_ptr<ShapeScene> two_material_bar(const StaticsOptions& statics) {
  auto plain = bar_scene(1.0, true, statics);
  const TetMesh& m = plain->mesh();
  VecXi regions(m.num_tets());
  for (Index e = 0; e < m.num_tets(); ++e) {
    double cy = 0.0;
    for (int a = 0; a < 4; ++a) cy += m.rest_positions()(m.tets()(e, a), 1) / 4.0;
    regions[e] = std::abs(cy) < 0.05 ? 1 : 0;
  }
  auto mesh = std::make_shared<const TetMesh>(m.rest_positions(), m.tets(), regions,
                                              std::vector<std::string>{"foam", "insert"});
  auto scene = std::make_shared<ShapeScene>(plain->robot_ptr(), mesh,
                                            std::vector<Material>{Material{42e3, 0.35, 55.0}, Material{90e3, 0.25, 30.0}},
                                            plain->gravity(), plain->grips().stiffness(), plain->theta0(), statics);
  for (const Grip& g : plain->grips().grips()) scene->add_grip(g.name, g.link, g.nodes);
  EXPECT_TRUE(scene->solve_reference().converged());
  return scene;
}

TEST(ShapeScene, ParameterSensitivityPerMaterialRegion) {
  StaticsOptions tight;
  tight.relative_tolerance = 1e-9;
  auto scene = two_material_bar(tight);
  ASSERT_TRUE(scene->solve(kBent).converged());
  const std::vector<std::string> names = scene->parameter_names();
  ASSERT_EQ(names.size(), 13u);  // 2 x (E, nu, rho), K, 2 x 3 offsets
  EXPECT_EQ(names[0], "youngs_modulus_foam");
  EXPECT_EQ(names[4], "poisson_ratio_insert");
  EXPECT_EQ(names[6], "grip_stiffness");
  const MatX S = scene->parameter_sensitivity();
  ASSERT_EQ(S.cols(), 13);
  const MatX F = scene->finite_difference_parameter_sensitivity(1e-5);
  for (Index k = 0; k < 7; ++k) {
    SCOPED_TRACE(names[static_cast<size_t>(k)]);
    ASSERT_GT(F.col(k).norm(), 0.0);
    EXPECT_LT(relative_error(S.col(k), F.col(k)), 1e-5) << S.col(k).norm() << " vs " << F.col(k).norm();
  }
  // the two regions' E act differently: the insert's cannot stand in for the foam's
  EXPECT_LT(std::abs(S.col(0).normalized().dot(S.col(3).normalized())), 0.99);
  // a scene of one material equal to both is the one-region bar
  SceneParameters same = scene->parameters();
  same.materials = {Material{50e3, 0.3, 40}, Material{50e3, 0.3, 40}};
  ASSERT_TRUE(scene->set_parameters(same).converged());
  auto plain = bar_scene(1.0, true, tight);
  ASSERT_TRUE(plain->solve(kBent).converged());
  EXPECT_LT(max_node_distance(scene->positions(), plain->positions()), 1e-7);
  // one material for a two-region mesh is refused, naming the count
  SceneParameters one = scene->parameters();
  one.materials.pop_back();
  EXPECT_THROW(scene->set_parameters(one), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
