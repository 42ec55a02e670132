target_sources(pliant_core PRIVATE
  tet_mesh.hpp tet_mesh.cpp
  generators.hpp generators.cpp
  surface_mesh.hpp surface_mesh.cpp)
