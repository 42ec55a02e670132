#include <pliant/mesh/surface_mesh.hpp>

#include <gtest/gtest.h>

#include <fstream>

namespace pliant {
namespace {

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = std::string(PLIANT_TEST_DATA_DIR) + "/" + name;
  std::ofstream(path) << text;
  return path;
}

TEST(SurfaceMesh, LoadsObjQuadsAsTriangles) {
  // unit cube with 6 quad faces
  const std::string path = write_file("cube.obj",
                                      "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
                                      "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n");
  const SurfaceMesh m = load_surface_mesh(path);
  EXPECT_EQ(m.faces.rows(), 12);
  EXPECT_EQ(m.vertices.rows(), 8);
  EXPECT_TRUE(m.vertices.colwise().maxCoeff().isApprox(Eigen::RowVector3d(1, 1, 1)));
}

TEST(SurfaceMesh, LoadsAsciiStl) {
  const std::string path = write_file("tri.stl",
                                      "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 2 0 0\n"
                                      "vertex 0 3 0\nendloop\nendfacet\nendsolid t\n");
  const SurfaceMesh m = load_surface_mesh(path);
  EXPECT_EQ(m.faces.rows(), 1);
  EXPECT_DOUBLE_EQ(m.vertices.col(1).maxCoeff(), 3.0);
}

TEST(SurfaceMesh, MissingOrEmptyFileNamesThePath) {
  try {
    load_surface_mesh("/nonexistent/part.stl");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/part.stl"), std::string::npos);
  }
  const std::string path = write_file("points.obj", "v 0 0 0\nv 1 0 0\n");
  EXPECT_THROW(load_surface_mesh(path), std::invalid_argument);
}

}  // namespace
}  // namespace pliant
