# The one Python extension: pliant._core, built with nanobind from the files of this folder.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT RESULT_VARIABLE _nb_result)
if(NOT _nb_result EQUAL 0)
  message(FATAL_ERROR "nanobind is not installed for ${Python_EXECUTABLE}: pip install nanobind "
                      "(or run `bash .ci/setup.sh`).")
endif()
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_core NB_STATIC
  module.cpp
  common.hpp
  mesh.cpp
  fem.cpp
  kinematics.cpp
  control.cpp
  stream.cpp)
target_link_libraries(_core PRIVATE pliant::core)
install(TARGETS _core LIBRARY DESTINATION pliant)
