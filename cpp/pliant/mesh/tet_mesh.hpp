#pragma once
/// @file
/// The tetrahedral mesh of an elastic object: rest positions and linear tetrahedra.

#include <pliant/common/types.hpp>

#include <string>
#include <vector>

namespace pliant {

/// Immutable tetrahedral mesh, validated on construction.
///
/// A tetrahedron (a, b, c, d) is positively oriented when det[b-a, c-a, d-a] > 0; every element
/// must be, with a volume above a small fraction of the mesh's bounding box, and every node must
/// belong to some element (an unused node has no stiffness and would make statics singular).
class TetMesh {
 public:
  /// @param[in] rest_positions #V x 3 rest positions in metres, finite.
  /// @param[in] tets #T x 4 node indices in [0, #V), positively oriented, non-degenerate.
  /// @throws std::invalid_argument naming the first offending node or element.
  TetMesh(ConstRef<MatX3> rest_positions, ConstRef<MatX4i> tets);
  /// A mesh made of several material regions (e.g. a Gmsh file's physical volumes): element e
  /// belongs to region element_regions[e], in [0, #R), named region_names[that]. Each region must
  /// have an element; names are unique, non-empty and free of whitespace and commas (they become
  /// parts of parameter names such as youngs_modulus_<region>).
  /// @throws std::invalid_argument as above, or naming the bad region label or name.
  TetMesh(ConstRef<MatX3> rest_positions, ConstRef<MatX4i> tets, ConstRef<VecXi> element_regions,
          std::vector<std::string> region_names);

  Index num_nodes() const { return rest_positions_.rows(); }
  Index num_tets() const { return tets_.rows(); }
  /// #V x 3 rest positions (m).
  const MatX3& rest_positions() const { return rest_positions_; }
  /// #T x 4 node indices.
  const MatX4i& tets() const { return tets_; }
  /// #T rest volumes (m^3), all positive.
  const VecX& rest_volumes() const { return rest_volumes_; }
  /// Sum of the rest volumes (m^3).
  double total_volume() const { return total_volume_; }
  /// Mean edge length of the elements at rest (m): the mesh size h.
  double mean_edge_length() const { return mean_edge_length_; }
  /// #F x 3 boundary triangles, counter-clockwise seen from outside (outward normals).
  MatX3i boundary_faces() const;
  /// Number of material regions: 1 for a mesh made without regions.
  Index num_regions() const { return region_names_.empty() ? 1 : static_cast<Index>(region_names_.size()); }
  /// #T region of each element, in [0, num_regions()) (all 0 without regions).
  const VecXi& element_regions() const { return element_regions_; }
  /// The regions' names; empty for a mesh made without regions (one unnamed region).
  const std::vector<std::string>& region_names() const { return region_names_; }
  /// Lower and upper corners of the axis-aligned bounding box of the rest positions (m).
  Vec3 bbox_min() const { return rest_positions_.colwise().minCoeff().transpose(); }
  Vec3 bbox_max() const { return rest_positions_.colwise().maxCoeff().transpose(); }

 private:
  MatX3 rest_positions_;
  MatX4i tets_;
  VecXi element_regions_;
  std::vector<std::string> region_names_;
  VecX rest_volumes_;
  double total_volume_ = 0.0;
  double mean_edge_length_ = 0.0;
};

/// Signed volume of the tetrahedron (a, b, c, d): det[b-a, c-a, d-a] / 6.
inline double signed_tet_volume(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return (b - a).cross(c - a).dot(d - a) / 6.0;
}

}  // namespace pliant
