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

std::string collada_triangle(const std::string& up_axis) {
  return R"(<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>)" + up_axis + R"(</up_axis></asset>
  <library_geometries><geometry id="tri"><mesh>
    <source id="pos"><float_array id="pos-array" count="9">0 0 0 1 0 0 0 2 3</float_array>
      <technique_common><accessor source="#pos-array" count="3" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="verts"><input semantic="POSITION" source="#pos"/></vertices>
    <triangles count="1"><input semantic="VERTEX" source="#verts" offset="0"/><p>0 1 2</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#tri"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
)";
}

bool has_vertex(const SurfaceMesh& m, const Eigen::RowVector3d& v) {
  for (Index i = 0; i < m.vertices.rows(); ++i)
    if ((m.vertices.row(i) - v).norm() < 1e-6) return true;
  return false;
}

TEST(SurfaceMesh, ColladaComesOutZUp) {
  // assimp alone returns the Z_UP triangle's (0, 2, 3) as (0, 3, -2)
  const SurfaceMesh z_up = load_surface_mesh(write_file("tri_z_up.dae", collada_triangle("Z_UP")));
  ASSERT_EQ(z_up.faces.rows(), 1);
  EXPECT_TRUE(has_vertex(z_up, Eigen::RowVector3d(0, 2, 3)));
  EXPECT_TRUE(has_vertex(z_up, Eigen::RowVector3d(1, 0, 0)));
  // a Y_UP file's y is the height: it ends on z
  const SurfaceMesh y_up = load_surface_mesh(write_file("tri_y_up.DAE", collada_triangle("Y_UP")));
  EXPECT_TRUE(has_vertex(y_up, Eigen::RowVector3d(0, -3, 2)));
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
