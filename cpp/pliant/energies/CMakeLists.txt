target_sources(pliant_core PRIVATE
  energy.hpp
  neo_hookean_energy.hpp neo_hookean_energy.cpp
  gravity_energy.hpp gravity_energy.cpp
  anchor_springs.hpp anchor_springs.cpp)
