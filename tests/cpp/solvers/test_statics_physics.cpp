// Physics checks of the statics solver: patch test, uniform dilation, cantilever vs Euler-Bernoulli.
#include <pliant/energies/gravity_energy.hpp>
#include <pliant/energies/neo_hookean_energy.hpp>
#include <pliant/mesh/generators.hpp>
#include <pliant/solvers/statics_solver.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace pliant {
namespace {

std::vector<Index> boundary_nodes(const TetMesh& mesh) {
  std::vector<char> on(static_cast<size_t>(mesh.num_nodes()), 0);
  const MatX3i F = mesh.boundary_faces();
  for (Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k) on[static_cast<size_t>(F(f, k))] = 1;
  std::vector<Index> ids;
  for (Index i = 0; i < mesh.num_nodes(); ++i)
    if (on[static_cast<size_t>(i)]) ids.push_back(i);
  return ids;
}

// Boundary nodes held on an affine map x = A X + b; returns the solved positions.
VecX solve_with_affine_boundary(const std::shared_ptr<const TetMesh>& mesh, const Mat3& A, const Vec3& b,
                                const Material& material, StaticsSummary* summary) {
  auto problem = std::make_shared<StaticsProblem>(mesh);
  problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, material));
  StaticsOptions opt;
  opt.relative_tolerance = 1e-12;
  StaticsSolver solver(problem, opt);
  const std::vector<Index> ids = boundary_nodes(*mesh);
  VecXi nodes(static_cast<Index>(ids.size()));
  MatX3 at(static_cast<Index>(ids.size()), 3);
  for (size_t k = 0; k < ids.size(); ++k) {
    nodes[static_cast<Index>(k)] = ids[k];
    at.row(static_cast<Index>(k)) = (A * mesh->rest_positions().row(ids[k]).transpose() + b).transpose();
  }
  solver.set_fixed_nodes(nodes, at);
  // start from the rest shape moved by b: admissible, and the interior is not yet affine
  MatX3 start = mesh->rest_positions();
  start.rowwise() += b.transpose();
  *summary = solver.solve(start);
  return solver.positions();
}

TEST(StaticsPhysics, PatchTestReproducesAffineDeformation) {
  // 4 x 3 x 3 cells: interior nodes exist and start at rest, away from the affine state
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.04, 0.03, 0.03), {4, 3, 3}));
  Mat3 A;
  A << 1.10, 0.05, -0.02, 0.03, 0.95, 0.04, -0.01, 0.02, 1.05;
  const Vec3 b(0.01, -0.02, 0.005);
  StaticsSummary s;
  const VecX x = solve_with_affine_boundary(mesh, A, b, Material{50e3, 0.3, 40}, &s);
  ASSERT_TRUE(s.converged()) << s.brief_report();
  double err = 0.0;
  for (Index i = 0; i < mesh->num_nodes(); ++i)
    err = std::max(err, (x.segment<3>(3 * i) - (A * mesh->rest_positions().row(i).transpose() + b)).norm());
  EXPECT_LT(err, 1e-12);  // round-off of a 4 cm object
  // and the interior force there is round-off too: at most 1e-9 of E h^2
  EXPECT_LT(s.residual, 1e-9 * 50e3 * mesh->mean_edge_length() * mesh->mean_edge_length());
}

TEST(StaticsPhysics, UniformDilationStressMatchesClosedForm) {
  auto mesh = std::make_shared<const TetMesh>(make_box(Vec3(0.03, 0.03, 0.03), {3, 3, 3}));
  const Material material{50e3, 0.3, 40};
  const double s_ = 1.2;
  StaticsSummary s;
  const VecX x = solve_with_affine_boundary(mesh, s_ * Mat3::Identity(), Vec3::Zero(), material, &s);
  ASSERT_TRUE(s.converged()) << s.brief_report();
  NeoHookeanEnergy energy(mesh, material);
  const MatX P = energy.stresses(x);
  // P = (mu (s - 1/s) + 3 lambda ln s / s) I
  const double p = material.mu() * (s_ - 1.0 / s_) + 3.0 * material.lame_lambda() * std::log(s_) / s_;
  for (Index e = 0; e < P.rows(); ++e) {
    const Eigen::Matrix<double, 9, 1> row = P.row(e).transpose();
    const Eigen::Map<const Mat3> Pe(row.data());
    EXPECT_LT((Mat3(Pe) - p * Mat3::Identity()).norm(), 1e-8 * p) << "element " << e;
  }
  EXPECT_NEAR(energy.volume_ratios(x).mean(), s_ * s_ * s_, 1e-12);
}

// Cantilever clamped at x = 0 under gravity scaled so the tip moves about 0.1% of the length.
double cantilever_tip_ratio(int cells_across, int cells_along) {
  const double L = 0.32, h = 0.03;
  const Material material{50e3, 0.3, 40};
  const Vec3 g(0, 0, -9.81e-3);
  auto mesh = std::make_shared<const TetMesh>(
      make_box(Vec3(L, h, h), {cells_along, cells_across, cells_across}, Vec3(L / 2, 0, 0)));
  auto problem = std::make_shared<StaticsProblem>(mesh);
  problem->add_energy(std::make_shared<NeoHookeanEnergy>(mesh, material));
  problem->add_energy(std::make_shared<GravityEnergy>(*mesh, material.density, g));
  StaticsOptions opt;
  opt.relative_tolerance = 1e-8;
  StaticsSolver solver(problem, opt);
  std::vector<Index> clamp, tip;
  for (Index i = 0; i < mesh->num_nodes(); ++i) {
    if (mesh->rest_positions()(i, 0) < 1e-12) clamp.push_back(i);
    if (mesh->rest_positions()(i, 0) > L - 1e-12) tip.push_back(i);
  }
  VecXi nodes = Eigen::Map<VecXi>(clamp.data(), static_cast<Index>(clamp.size()));
  MatX3 at(nodes.size(), 3);
  for (Index k = 0; k < nodes.size(); ++k) at.row(k) = mesh->rest_positions().row(nodes[k]);
  solver.set_fixed_nodes(nodes, at);
  const StaticsSummary s = solver.solve();
  EXPECT_TRUE(s.converged()) << s.brief_report();
  double w = 0;
  for (Index i : tip) w += mesh->rest_positions()(i, 2) - solver.positions()[3 * i + 2];
  w /= static_cast<double>(tip.size());
  const double q = material.density * h * h * std::abs(g.z());
  const double I = h * h * h * h / 12.0;
  const double euler_bernoulli = q * L * L * L * L / (8.0 * material.youngs_modulus * I);
  return w / euler_bernoulli;
}

TEST(StaticsPhysics, CantileverConvergesTowardEulerBernoulli) {
  const double coarse = cantilever_tip_ratio(2, 20);
  const double medium = cantilever_tip_ratio(4, 40);
  const double fine = cantilever_tip_ratio(6, 60);
  std::printf("cantilever tip / Euler-Bernoulli: %.4f (2x2x20), %.4f (4x4x40), %.4f (6x6x60)\n", coarse, medium,
              fine);
  // Linear tets lock in bending: too stiff, approaching the beam from below as h -> 0.
  EXPECT_LT(coarse, medium);
  EXPECT_LT(medium, fine);
  EXPECT_GT(fine, 0.85);
  EXPECT_LT(fine, 1.0);
  // Richardson extrapolation of the two finer meshes (error ~ h^2) must land within 5% of the
  // formula: Euler-Bernoulli neglects shear (Timoshenko adds about 1% at L/h = 10.7) and the
  // fully clamped end face, so agreement closer than a few percent is not expected.
  const double extrapolated = (fine * 36.0 - medium * 16.0) / 20.0;
  EXPECT_NEAR(extrapolated, 1.0, 0.05);
}

}  // namespace
}  // namespace pliant
