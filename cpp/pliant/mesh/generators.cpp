#include "generators.hpp"

#include <pliant/common/errors.hpp>

#include <cmath>
#include <functional>
#include <vector>

namespace pliant {
namespace {

// Kept-cell mask over a hex grid; nodes touched by no kept cell are dropped and renumbered.
// Largest grid the generators build: 6 tets a cell, so 5 million cells are 30 million tets (about
// 1 GB of mesh alone and far beyond what statics can factorize in memory here). Checked before
// anything is allocated, so a typo in a cell count is an error, not an out-of-memory crash.
constexpr double kMaxGridCells = 5e6;

TetMesh hex_grid_to_tets(const Vec3& origin, const Vec3& cell_size, const std::array<int, 3>& cells,
                         const std::function<bool(int, int, int)>& keep) {
  const double total = static_cast<double>(cells[0]) * cells[1] * cells[2];
  if (total > kMaxGridCells)
    throw_invalid("mesh generator: ", cells[0], " x ", cells[1], " x ", cells[2], " = ", total,
                  " cells (", 6 * total, " tetrahedra) exceeds the limit of ", kMaxGridCells, " cells");
  const int nx = cells[0] + 1, ny = cells[1] + 1, nz = cells[2] + 1;
  auto grid_id = [&](int i, int j, int k) { return (static_cast<Index>(k) * ny + j) * nx + i; };
  std::vector<Index> node_id(static_cast<size_t>(nx) * ny * nz, -1);
  std::vector<std::array<Index, 4>> tets;
  std::vector<Vec3> nodes;
  auto use = [&](int i, int j, int k) {
    Index& id = node_id[static_cast<size_t>(grid_id(i, j, k))];
    if (id < 0) {
      id = static_cast<Index>(nodes.size());
      nodes.push_back(origin + Vec3(i * cell_size.x(), j * cell_size.y(), k * cell_size.z()));
    }
    return id;
  };
  // the 6 monotone paths from corner 000 to 111, one per axis permutation
  static constexpr int kPerm[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < cells[2]; ++k)
    for (int j = 0; j < cells[1]; ++j)
      for (int i = 0; i < cells[0]; ++i) {
        if (!keep(i, j, k)) continue;
        for (const auto& p : kPerm) {
          std::array<int, 3> c{i, j, k};
          std::array<Index, 4> t{};
          t[0] = use(c[0], c[1], c[2]);
          for (int s = 0; s < 3; ++s) {
            ++c[static_cast<size_t>(p[s])];
            t[static_cast<size_t>(s + 1)] = use(c[0], c[1], c[2]);
          }
          tets.push_back(t);
        }
      }
  MatX3 X(static_cast<Index>(nodes.size()), 3);
  for (size_t v = 0; v < nodes.size(); ++v) X.row(static_cast<Index>(v)) = nodes[v].transpose();
  MatX4i T(static_cast<Index>(tets.size()), 4);
  for (size_t e = 0; e < tets.size(); ++e) {
    auto t = tets[e];
    const double vol = signed_tet_volume(X.row(t[0]).transpose(), X.row(t[1]).transpose(),
                                         X.row(t[2]).transpose(), X.row(t[3]).transpose());
    if (vol < 0) std::swap(t[2], t[3]);  // odd permutations come out negative
    for (int q = 0; q < 4; ++q) T(static_cast<Index>(e), q) = t[static_cast<size_t>(q)];
  }
  return TetMesh(X, T);
}

}  // namespace

TetMesh make_box(const Vec3& size, const std::array<int, 3>& cells, const Vec3& center) {
  for (int a = 0; a < 3; ++a) {
    if (!(size[a] > 0.0) || !std::isfinite(size[a]))
      throw_invalid("make_box: size must be positive and finite, got (", size.x(), ", ", size.y(), ", ",
                    size.z(), ")");
    if (cells[static_cast<size_t>(a)] < 1)
      throw_invalid("make_box: cells must be >= 1 along each axis, got (", cells[0], ", ", cells[1], ", ",
                    cells[2], ")");
  }
  const Vec3 cell_size(size.x() / cells[0], size.y() / cells[1], size.z() / cells[2]);
  return hex_grid_to_tets(center - size / 2.0, cell_size, cells, [](int, int, int) { return true; });
}

TetMesh make_square_frame(double outer_size, double bar_width, double thickness, int cells_across,
                          int layers) {
  if (!(outer_size > 0) || !(bar_width > 0) || !(thickness > 0))
    throw_invalid("make_square_frame: outer_size, bar_width and thickness must be positive");
  if (!(2.0 * bar_width < outer_size))
    throw_invalid("make_square_frame: bar_width ", bar_width, " leaves no hole in a frame of outer size ",
                  outer_size, " (need 2 * bar_width < outer_size)");
  if (cells_across < 1 || layers < 1)
    throw_invalid("make_square_frame: cells_across and layers must be >= 1");
  // choose the in-plane cell count so the bar width is a whole number of cells
  const double h = bar_width / cells_across;
  const int n = static_cast<int>(std::lround(outer_size / h));
  const double cell = outer_size / n;
  const int bar = cells_across;
  const std::array<int, 3> cells{n, n, layers};
  const Vec3 cell_size(cell, cell, thickness / layers);
  const Vec3 origin(-outer_size / 2, -outer_size / 2, -thickness / 2);
  return hex_grid_to_tets(origin, cell_size, cells, [&](int i, int j, int) {
    return i < bar || j < bar || i >= n - bar || j >= n - bar;
  });
}

}  // namespace pliant
