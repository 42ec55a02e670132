#include "tet_mesh.hpp"

#include <pliant/common/errors.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <vector>

namespace pliant {

TetMesh::TetMesh(ConstRef<MatX3> rest_positions, ConstRef<MatX4i> tets)
    : rest_positions_(rest_positions), tets_(tets) {
  const Index n = rest_positions_.rows();
  const Index m = tets_.rows();
  if (n < 4) throw_invalid("TetMesh: rest_positions must have at least 4 nodes, got ", n);
  if (m < 1) throw_invalid("TetMesh: tets must have at least one element, got 0");
  for (Index i = 0; i < n; ++i)
    if (!rest_positions_.row(i).allFinite())
      throw_invalid("TetMesh: node ", i, " has a non-finite rest position (", rest_positions_(i, 0), ", ",
                    rest_positions_(i, 1), ", ", rest_positions_(i, 2), ")");

  std::vector<char> used(static_cast<size_t>(n), 0);
  for (Index e = 0; e < m; ++e) {
    for (int k = 0; k < 4; ++k) {
      const Index v = tets_(e, k);
      if (v < 0 || v >= n)
        throw_invalid("TetMesh: element ", e, " references node ", v, ", outside [0, ", n, ")");
      for (int j = 0; j < k; ++j)
        if (tets_(e, j) == v) throw_invalid("TetMesh: element ", e, " repeats node ", v, " (degenerate)");
      used[static_cast<size_t>(v)] = 1;
    }
  }
  for (Index i = 0; i < n; ++i)
    if (!used[static_cast<size_t>(i)])
      throw_invalid("TetMesh: node ", i, " is not used by any element (an unused node has no stiffness)");

  // degenerate means tiny relative to the object, not below an absolute number
  const double diag = (bbox_max() - bbox_min()).norm();
  const double min_volume = 1e-12 * diag * diag * diag;
  rest_volumes_.resize(m);
  double edge_sum = 0.0;
  for (Index e = 0; e < m; ++e) {
    const Vec3 a = rest_positions_.row(tets_(e, 0)).transpose();
    const Vec3 b = rest_positions_.row(tets_(e, 1)).transpose();
    const Vec3 c = rest_positions_.row(tets_(e, 2)).transpose();
    const Vec3 d = rest_positions_.row(tets_(e, 3)).transpose();
    const double v = signed_tet_volume(a, b, c, d);
    if (v < 0.0)
      throw_invalid("TetMesh: element ", e, " is inverted (signed volume ", v,
                    " m^3); swap two of its nodes to orient it positively");
    if (v <= min_volume)
      throw_invalid("TetMesh: element ", e, " is degenerate (volume ", v, " m^3, below ", min_volume, ")");
    rest_volumes_[e] = v;
    edge_sum += (b - a).norm() + (c - a).norm() + (d - a).norm() + (c - b).norm() + (d - b).norm() +
                (d - c).norm();
  }
  total_volume_ = rest_volumes_.sum();
  mean_edge_length_ = edge_sum / (6.0 * static_cast<double>(m));
  element_regions_ = VecXi::Zero(m);
}

TetMesh::TetMesh(ConstRef<MatX3> rest_positions, ConstRef<MatX4i> tets, ConstRef<VecXi> element_regions,
                 std::vector<std::string> region_names)
    : TetMesh(rest_positions, tets) {
  const Index m = num_tets();
  const Index r = static_cast<Index>(region_names.size());
  PLIANT_CHECK_SIZE(element_regions.size(), m, "TetMesh: size of element_regions (one per element)");
  if (r < 1) throw_invalid("TetMesh: region_names must name at least one region");
  for (Index k = 0; k < r; ++k) {
    const std::string& name = region_names[static_cast<size_t>(k)];
    if (name.empty()) throw_invalid("TetMesh: region ", k, " has an empty name");
    if (name.find_first_of(" \t\n\r,") != std::string::npos)
      throw_invalid("TetMesh: region name '", name, "' contains whitespace or a comma");
    for (Index j = 0; j < k; ++j)
      if (region_names[static_cast<size_t>(j)] == name) throw_invalid("TetMesh: region name '", name, "' is used twice");
  }
  std::vector<Index> count(static_cast<size_t>(r), 0);
  for (Index e = 0; e < m; ++e) {
    const Index g = element_regions[e];
    if (g < 0 || g >= r) throw_invalid("TetMesh: element ", e, " is in region ", g, ", outside [0, ", r, ")");
    ++count[static_cast<size_t>(g)];
  }
  for (Index k = 0; k < r; ++k)
    if (count[static_cast<size_t>(k)] == 0)
      throw_invalid("TetMesh: region '", region_names[static_cast<size_t>(k)], "' has no element");
  element_regions_ = element_regions;
  region_names_ = std::move(region_names);
}

MatX3i TetMesh::boundary_faces() const {
  // outward faces of a positively oriented tet (a, b, c, d)
  static constexpr int kFaces[4][3] = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  std::map<std::array<Index, 3>, std::pair<int, std::array<Index, 3>>> count;
  for (Index e = 0; e < num_tets(); ++e) {
    for (const auto& f : kFaces) {
      std::array<Index, 3> face{tets_(e, f[0]), tets_(e, f[1]), tets_(e, f[2])};
      std::array<Index, 3> key = face;
      std::sort(key.begin(), key.end());
      auto it = count.find(key);
      if (it == count.end())
        count.emplace(key, std::make_pair(1, face));
      else
        ++it->second.first;
    }
  }
  std::vector<std::array<Index, 3>> faces;
  for (const auto& kv : count)
    if (kv.second.first == 1) faces.push_back(kv.second.second);
  MatX3i out(static_cast<Index>(faces.size()), 3);
  for (size_t i = 0; i < faces.size(); ++i)
    for (int k = 0; k < 3; ++k) out(static_cast<Index>(i), k) = faces[i][static_cast<size_t>(k)];
  return out;
}

}  // namespace pliant
