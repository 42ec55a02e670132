#pragma once
/// @file
/// Mesh generators: regular hex grids split into consistently oriented tetrahedra.

#include <pliant/mesh/tet_mesh.hpp>

#include <array>

namespace pliant {

/// Box [center - size/2, center + size/2] on a grid of cells[0] x cells[1] x cells[2] hexahedra,
/// each split into 6 tetrahedra around its main diagonal (Kuhn/Freudenthal split, conforming
/// across cells). #T = 6 * cells product, #V = product of (cells + 1).
/// @param[in] size edge lengths along x, y, z (m), positive.
/// @param[in] cells number of cells along x, y, z, each >= 1.
/// @param[in] center centre of the box (m).
/// @throws std::invalid_argument for a non-positive size or cell count.
TetMesh make_box(const Vec3& size, const std::array<int, 3>& cells, const Vec3& center = Vec3::Zero());

/// Square frame in the x-y plane, centred at the origin: a square of side outer_size with a
/// centred square hole, bars of width bar_width, thickness along z. Cells are cubes of about
/// bar_width / cells_across, with layers cells through the thickness.
/// @throws std::invalid_argument when the bars would not leave a hole or a count is < 1.
TetMesh make_square_frame(double outer_size, double bar_width, double thickness, int cells_across,
                          int layers);

}  // namespace pliant
