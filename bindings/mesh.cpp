#include "common.hpp"

#include <pliant/mesh/generators.hpp>
#include <pliant/mesh/surface_mesh.hpp>
#include <pliant/mesh/tet_mesh.hpp>

#include <sstream>
#include <stdexcept>
#include <string>

namespace pliant::bindings {

void bind_mesh(nb::module_& m) {
  nb::class_<TetMesh>(m, "TetMesh",
                      "Immutable tetrahedral mesh (rest positions in metres, linear tetrahedra).\n\n"
                      "Validated on construction: finite coordinates, indices in range, every element\n"
                      "positively oriented (det[b-a, c-a, d-a] > 0) and non-degenerate, every node used.\n"
                      "A violation raises ValueError naming the node or element.")
      // Eigen's caster would truncate float indices (T + 0.7 -> T): refuse any non-integer array
      // first, and hand integer ones on to the constructor below
      .def(
          "__init__",
          [](TetMesh*, nb::handle, nb::ndarray<nb::ro> tets) {
            const auto code = static_cast<nb::dlpack::dtype_code>(tets.dtype().code);
            if (code == nb::dlpack::dtype_code::Int || code == nb::dlpack::dtype_code::UInt) throw nb::next_overload();
            throw std::invalid_argument(
                std::string("TetMesh: tets must be integer node indices (m, 4), got an array of ") +
                (code == nb::dlpack::dtype_code::Bool ? "booleans" : "floating-point numbers") +
                ": indices are not rounded or truncated here (use .astype(int) on whole values)");
          },
          "rest_positions"_a, "tets"_a)
      .def(nb::init<ConstRef<MatX3>, ConstRef<MatX4i>>(), "rest_positions"_a, "tets"_a,
           "rest_positions: (n, 3) float64, metres. tets: (m, 4) int64 node indices.")
      .def(nb::init<ConstRef<MatX3>, ConstRef<MatX4i>, ConstRef<VecXi>, std::vector<std::string>>(),
           "rest_positions"_a, "tets"_a, "element_regions"_a, "region_names"_a,
           "A mesh of several material regions: element_regions (m,) int64 in [0, #regions), region_names\n"
           "one unique name per region (no whitespace or commas); every region must have an element.")
      .def_prop_ro("num_nodes", &TetMesh::num_nodes)
      .def_prop_ro("num_tets", &TetMesh::num_tets)
      .def_prop_ro("rest_positions", &TetMesh::rest_positions, "(n, 3) rest positions (m).")
      .def_prop_ro("tets", &TetMesh::tets, "(m, 4) node indices.")
      .def_prop_ro("rest_volumes", &TetMesh::rest_volumes, "(m,) rest volumes (m^3).")
      .def_prop_ro("total_volume", &TetMesh::total_volume, "Sum of rest volumes (m^3).")
      .def_prop_ro("mean_edge_length", &TetMesh::mean_edge_length, "Mean element edge length h (m).")
      .def_prop_ro("num_regions", &TetMesh::num_regions, "Material regions (1 for a mesh made without regions).")
      .def_prop_ro("element_regions", &TetMesh::element_regions, "(m,) region of each element (all 0 without regions).")
      .def_prop_ro("region_names", &TetMesh::region_names, "The regions' names ([] for a mesh made without regions).")
      .def("boundary_faces", &TetMesh::boundary_faces, "(f, 3) boundary triangles with outward normals.")
      .def_prop_ro("bbox_min", &TetMesh::bbox_min)
      .def_prop_ro("bbox_max", &TetMesh::bbox_max)
      .def("__repr__", [](const TetMesh& t) {
        std::ostringstream s;
        s << "TetMesh(num_nodes=" << t.num_nodes() << ", num_tets=" << t.num_tets();
        if (!t.region_names().empty()) {
          s << ", regions=[";
          for (size_t k = 0; k < t.region_names().size(); ++k) s << (k ? ", " : "") << t.region_names()[k];
          s << "]";
        }
        s << ")";
        return s.str();
      });

  m.def("make_box", &make_box, "size"_a, "cells"_a, "center"_a = Vec3::Zero(),
        "Box of edge lengths size (m) centred at center, cells[0] x cells[1] x cells[2] hexahedra\n"
        "each split into 6 tetrahedra (conforming, positively oriented).");
  m.def("make_square_frame", &make_square_frame, "outer_size"_a, "bar_width"_a, "thickness"_a,
        "cells_across"_a = 3, "layers"_a = 2,
        "Square frame in the x-y plane centred at the origin (m): outer side outer_size, bars of\n"
        "width bar_width (cells_across cells), thickness along z (layers cells).");

  nb::class_<SurfaceMesh>(m, "SurfaceMesh", "Triangle mesh: vertices (n, 3) and faces (f, 3).")
      .def_ro("vertices", &SurfaceMesh::vertices)
      .def_ro("faces", &SurfaceMesh::faces);
  m.def("load_surface_mesh", &load_surface_mesh, "path"_a, nb::call_guard<nb::gil_scoped_release>(),
        "Read STL, OBJ, DAE or any format assimp knows into one triangle mesh (file units).\n"
        "Raises ValueError naming the file when it cannot be read or has no triangles.");
  m.def("winding_numbers", &winding_numbers, "vertices"_a, "faces"_a, "points"_a,
        nb::call_guard<nb::gil_scoped_release>(),
        "Generalized winding number (#P,) of the triangles at each point: about 1 inside and 0 outside\n"
        "a closed outward-wound surface, robust to nested shells and duplicate triangles.");
}

}  // namespace pliant::bindings
