target_sources(pliant_core PRIVATE
  block_assembler.hpp block_assembler.cpp
  linear_solver.hpp linear_solver.cpp
  eigen_llt_solver.hpp eigen_llt_solver.cpp
  serial_openmp.hpp serial_openmp.cpp)
if(PLIANT_WITH_CHOLMOD)
  target_sources(pliant_core PRIVATE cholmod_solver.hpp cholmod_solver.cpp)
endif()
