#include <pliant/mesh/generators.hpp>

#include <gtest/gtest.h>

namespace pliant {
namespace {

TEST(MakeBox, CountsVolumesAndPlacement) {
  const TetMesh mesh = make_box(Vec3(0.32, 0.03, 0.03), {27, 3, 3}, Vec3(0.1, 0.0, 0.5));
  EXPECT_EQ(mesh.num_tets(), 6 * 27 * 3 * 3);
  EXPECT_EQ(mesh.num_nodes(), 28 * 4 * 4);
  EXPECT_NEAR(mesh.total_volume(), 0.32 * 0.03 * 0.03, 1e-15);
  EXPECT_TRUE((mesh.rest_volumes().array() > 0).all());
  // each cell's six tets have equal volume
  EXPECT_NEAR(mesh.rest_volumes().maxCoeff(), mesh.rest_volumes().minCoeff(), 1e-18);
  EXPECT_TRUE(mesh.bbox_min().isApprox(Vec3(0.1 - 0.16, -0.015, 0.5 - 0.015), 1e-14));
  EXPECT_TRUE(mesh.bbox_max().isApprox(Vec3(0.1 + 0.16, 0.015, 0.5 + 0.015), 1e-14));
}

TEST(MakeBox, ConformingAcrossCells) {
  // a conforming mesh has only the outer surface as boundary: 2 triangles per boundary quad
  const TetMesh mesh = make_box(Vec3(1, 1, 1), {4, 3, 2});
  EXPECT_EQ(mesh.boundary_faces().rows(), 2 * 2 * (4 * 3 + 3 * 2 + 4 * 2));
}

TEST(MakeBox, RejectsBadArguments) {
  EXPECT_THROW(make_box(Vec3(1, 0, 1), {1, 1, 1}), std::invalid_argument);
  EXPECT_THROW(make_box(Vec3(1, 1, 1), {1, 0, 1}), std::invalid_argument);
}

TEST(MakeSquareFrame, VolumeAndHole) {
  const TetMesh mesh = make_square_frame(0.2, 0.03, 0.015, 3, 2);
  EXPECT_NEAR(mesh.total_volume(), (0.2 * 0.2 - 0.14 * 0.14) * 0.015, 1e-14);
  EXPECT_EQ(mesh.num_tets(), 6 * (20 * 20 - 14 * 14) * 2);
  // the hole: no node strictly inside the inner square
  const auto& X = mesh.rest_positions();
  for (Index i = 0; i < X.rows(); ++i)
    EXPECT_FALSE(std::abs(X(i, 0)) < 0.07 - 1e-9 && std::abs(X(i, 1)) < 0.07 - 1e-9);
  // a ring (genus 1): outer 4 sides + inner 4 sides + top and bottom faces, all conforming
  const Index side_quads = (4 * 20 + 4 * 14) * 2;
  const Index cap_quads = 2 * (20 * 20 - 14 * 14);
  EXPECT_EQ(mesh.boundary_faces().rows(), 2 * (side_quads + cap_quads));
}

TEST(MakeSquareFrame, RejectsNoHole) {
  EXPECT_THROW(make_square_frame(0.1, 0.05, 0.01, 2, 1), std::invalid_argument);
  EXPECT_THROW(make_square_frame(0.1, 0.02, 0.01, 0, 1), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
