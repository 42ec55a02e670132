# The one library target of the core: pliant::core.
add_library(pliant_core)
add_library(pliant::core ALIAS pliant_core)

# Warnings live on a private interface target so users of pliant::core do not inherit them.
add_library(pliant_warnings INTERFACE)
target_compile_options(pliant_warnings INTERFACE
  $<$<CXX_COMPILER_ID:GNU,Clang>:-Wall -Wextra -Wpedantic -Wno-unused-parameter>)

if(PLIANT_SANITIZERS)
  target_compile_options(pliant_core PUBLIC -fsanitize=${PLIANT_SANITIZERS} -fno-omit-frame-pointer)
  target_link_options(pliant_core PUBLIC -fsanitize=${PLIANT_SANITIZERS})
endif()

configure_file(pliant/common/config.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/pliant/common/config.hpp)

target_include_directories(pliant_core PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}/generated>)
target_link_libraries(pliant_core
  PUBLIC Eigen3::Eigen
  PRIVATE pliant_warnings assimp::assimp pliant::urdfdom pliant::tinyxml PkgConfig::IPOPT)
if(PLIANT_WITH_CHOLMOD)
  target_link_libraries(pliant_core PRIVATE pliant::cholmod)
  # only to keep CHOLMOD's own OpenMP regions serial (see linalg/cholmod_solver.cpp)
  find_package(OpenMP COMPONENTS CXX)
  if(OpenMP_CXX_FOUND)
    target_link_libraries(pliant_core PRIVATE OpenMP::OpenMP_CXX)
  endif()
endif()
find_package(Threads REQUIRED)
target_link_libraries(pliant_core PUBLIC Threads::Threads ${CMAKE_DL_LIBS})

add_subdirectory(pliant)
