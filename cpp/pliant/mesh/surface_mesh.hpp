#pragma once
/// @file
/// Triangle surface meshes (STL, OBJ, DAE, ...) read through assimp, for display and fitting.

#include <pliant/common/types.hpp>

#include <string>

namespace pliant {

/// A triangle mesh: #V x 3 vertices and #F x 3 triangles.
struct SurfaceMesh {
  MatX3 vertices;
  MatX3i faces;
};

/// Load every mesh of a file through assimp into one triangle mesh (scene-graph transforms
/// applied, identical vertices joined, polygons triangulated). Units are those of the file.
/// @throws std::invalid_argument naming the file and assimp's reason when it cannot be read or
/// holds no triangles.
SurfaceMesh load_surface_mesh(const std::string& path);

}  // namespace pliant
