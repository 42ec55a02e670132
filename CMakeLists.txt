cmake_minimum_required(VERSION 3.18)
project(pliant VERSION 0.1.0 LANGUAGES CXX C)

# Options are namespaced; the Python module and tests are off when pliant is a subproject.
set(_pliant_top OFF)
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(_pliant_top ON)
endif()
option(PLIANT_BUILD_PYTHON "Build the nanobind module pliant._core" ${_pliant_top})
option(PLIANT_BUILD_TESTS "Build the GoogleTest suite (run with ctest)" ${_pliant_top})
option(PLIANT_WITH_CHOLMOD "Use SuiteSparse CHOLMOD (GPL supernodal module) for sparse Cholesky" ON)
set(PLIANT_SANITIZERS "" CACHE STRING "Sanitizers to enable, e.g. address,undefined")

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cpp/cmake)
include(pliant_dependencies)

add_subdirectory(cpp)
if(PLIANT_BUILD_PYTHON)
  add_subdirectory(bindings)
endif()
if(PLIANT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()

# Wheels carry the project's meshes; an editable checkout reads them from meshes/ directly.
if(PLIANT_BUILD_PYTHON)
  install(DIRECTORY meshes/ DESTINATION pliant/meshes)
endif()
