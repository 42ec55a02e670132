target_sources(pliant_core PRIVATE
  material.hpp material.cpp
  neo_hookean.hpp neo_hookean.cpp
  tet_element.hpp)
