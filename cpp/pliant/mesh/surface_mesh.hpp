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
/// COLLADA (.dae) files come out z-up as URDF expects: a Z_UP file in its own coordinates, a
/// Y_UP file with its y axis turned onto z.
/// @throws std::invalid_argument naming the file and assimp's reason when it cannot be read or
/// holds no triangles.
SurfaceMesh load_surface_mesh(const std::string& path);

/// Generalized winding number of a triangle soup at each point (Jacobson et al. 2013): the sum
/// of the triangles' signed solid angles over 4 pi. About 1 inside and 0 outside a closed,
/// outward-wound surface, and still near those values for nested shells, duplicated or
/// unwelded triangles and small holes, where parity and normal tests fail.
/// @param[in] vertices #V x 3. @param[in] faces #F x 3 indices into vertices.
/// @param[in] points #P x 3. @return size #P.
/// @throws std::invalid_argument for a face index outside [0, #V).
VecX winding_numbers(ConstRef<MatX3> vertices, ConstRef<MatX3i> faces, ConstRef<MatX3> points);

}  // namespace pliant
