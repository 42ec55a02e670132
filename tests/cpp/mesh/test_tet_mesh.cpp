#include <pliant/mesh/generators.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace pliant {
namespace {

MatX3 unit_tet_nodes() {
  MatX3 X(4, 3);
  X << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  return X;
}

MatX4i one_tet(Index a, Index b, Index c, Index d) {
  MatX4i T(1, 4);
  T << a, b, c, d;
  return T;
}

void expect_invalid(const MatX3& X, const MatX4i& T, const std::string& fragment) {
  try {
    TetMesh mesh(X, T);
    FAIL() << "expected std::invalid_argument containing '" << fragment << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(TetMesh, AcceptsPositiveTetAndComputesVolume) {
  TetMesh mesh(unit_tet_nodes(), one_tet(0, 1, 2, 3));
  EXPECT_EQ(mesh.num_nodes(), 4);
  EXPECT_EQ(mesh.num_tets(), 1);
  EXPECT_NEAR(mesh.total_volume(), 1.0 / 6.0, 1e-15);
  EXPECT_NEAR(mesh.mean_edge_length(), (3.0 + 3.0 * std::sqrt(2.0)) / 6.0, 1e-15);
}

TEST(TetMesh, InvertedElementIsNamed) {
  MatX3 X(5, 3);
  X << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1;
  MatX4i T(2, 4);
  T << 0, 1, 2, 3, 1, 3, 2, 4;  // second: det[b-a, c-a, d-a] < 0
  expect_invalid(X, T, "element 1 is inverted");
}

TEST(TetMesh, DegenerateElementIsNamed) {
  MatX3 X = unit_tet_nodes();
  X.row(3) << 0.5, 0.5, 0.0;  // coplanar with the other three
  expect_invalid(X, one_tet(0, 1, 2, 3), "element 0 is degenerate");
}

TEST(TetMesh, RepeatedNodeIsDegenerate) {
  expect_invalid(unit_tet_nodes(), one_tet(0, 1, 1, 3), "element 0 repeats node 1");
}

TEST(TetMesh, IndexOutOfRange) {
  expect_invalid(unit_tet_nodes(), one_tet(0, 1, 2, 4), "element 0 references node 4");
  expect_invalid(unit_tet_nodes(), one_tet(0, -1, 2, 3), "references node -1");
}

TEST(TetMesh, NonFiniteCoordinate) {
  MatX3 X = unit_tet_nodes();
  X(2, 1) = std::numeric_limits<double>::quiet_NaN();
  expect_invalid(X, one_tet(0, 1, 2, 3), "node 2 has a non-finite rest position");
  X(2, 1) = std::numeric_limits<double>::infinity();
  expect_invalid(X, one_tet(0, 1, 2, 3), "node 2");
}

TEST(TetMesh, UnusedNodeAndEmptyInput) {
  MatX3 X(5, 3);
  X << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 3, 3, 3;
  expect_invalid(X, one_tet(0, 1, 2, 3), "node 4 is not used");
  expect_invalid(unit_tet_nodes(), MatX4i(0, 4), "at least one element");
  expect_invalid(MatX3(3, 3), one_tet(0, 1, 2, 3), "at least 4 nodes");
}

TEST(TetMesh, BoundaryFacesAreClosedAndOutward) {
  const TetMesh mesh = make_box(Vec3(0.3, 0.2, 0.1), {3, 2, 2});
  const MatX3i F = mesh.boundary_faces();
  // 2 triangles per boundary quad
  EXPECT_EQ(F.rows(), 2 * 2 * (3 * 2 + 2 * 2 + 3 * 2));
  // divergence theorem: V = 1/3 sum_f (c_f . n_f) A_f with outward normals
  const auto& X = mesh.rest_positions();
  Vec3 area_sum = Vec3::Zero();
  double volume = 0.0;
  for (Index f = 0; f < F.rows(); ++f) {
    const Vec3 a = X.row(F(f, 0)), b = X.row(F(f, 1)), c = X.row(F(f, 2));
    const Vec3 n2a = (b - a).cross(c - a);  // 2 A n
    area_sum += n2a;
    volume += ((a + b + c) / 3.0).dot(n2a) / 6.0;
  }
  EXPECT_LT(area_sum.norm(), 1e-14);
  EXPECT_NEAR(volume, 0.3 * 0.2 * 0.1, 1e-15);
}

}  // namespace
}  // namespace pliant
