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

# Typing stubs for pliant._core, one .pyi per submodule (pliant/_core/__init__.pyi, fem.pyi, ...),
# written by nanobind's stubgen beside the installed module, so wheels and editable installs ship
# them. stubgen imports the module, so this runs once it is installed, in an interpreter that sees
# only the install prefix and the build's own numpy and nanobind (-S: no site-packages, so neither
# the source tree's pliant nor an editable install's hook is imported instead). A failure stops
# the install rather than leaving a package without stubs.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, numpy, nanobind; print(os.pathsep.join(os.path.dirname(os.path.dirname(m.__file__)) for m in (numpy, nanobind)))"
  OUTPUT_VARIABLE _pliant_stubgen_path OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _pliant_numpy_result)
if(NOT _pliant_numpy_result EQUAL 0)
  message(FATAL_ERROR "the stubs of pliant._core need numpy and nanobind in ${Python_EXECUTABLE}: pip install numpy nanobind")
endif()
install(CODE "
  execute_process(
    COMMAND \"${CMAKE_COMMAND}\" -E env \"PYTHONPATH=\${CMAKE_INSTALL_PREFIX}:${_pliant_stubgen_path}\"
            \"${Python_EXECUTABLE}\" -S -m nanobind.stubgen -q -r -m pliant._core -O pliant
    WORKING_DIRECTORY \"\${CMAKE_INSTALL_PREFIX}\"
    RESULT_VARIABLE _pliant_stubgen_result)
  if(NOT _pliant_stubgen_result EQUAL 0)
    message(FATAL_ERROR \"nanobind stubgen failed for pliant._core (exit \${_pliant_stubgen_result})\")
  endif()")
