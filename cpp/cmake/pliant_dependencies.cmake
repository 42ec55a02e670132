# Finds the five packages of the design card from Debian 12. A missing one stops the configure
# with the apt package that provides it, instead of a generic CMake message.
include(FindPackageHandleStandardArgs)

macro(pliant_require found what apt_package)
  if(NOT ${found})
    message(FATAL_ERROR
      "pliant needs ${what}, which was not found.\n"
      "On Debian/Ubuntu install it with:  sudo apt-get install ${apt_package}\n"
      "(or run `bash .ci/setup.sh`, which installs every dependency).")
  endif()
endmacro()

# Eigen 3.4
find_package(Eigen3 3.4 CONFIG QUIET)
pliant_require(Eigen3_FOUND "Eigen 3.4" libeigen3-dev)

# SuiteSparse 5.12 ships no CMake config: find CHOLMOD's header and library directly.
if(PLIANT_WITH_CHOLMOD)
  find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
  find_library(CHOLMOD_LIBRARY cholmod)
  find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig)
  set(_cholmod_ok FALSE)
  if(CHOLMOD_INCLUDE_DIR AND CHOLMOD_LIBRARY AND SUITESPARSECONFIG_LIBRARY)
    set(_cholmod_ok TRUE)
  endif()
  pliant_require(_cholmod_ok "SuiteSparse CHOLMOD (or configure with -DPLIANT_WITH_CHOLMOD=OFF)"
                 libsuitesparse-dev)
  if(NOT TARGET pliant::cholmod)
    add_library(pliant::cholmod INTERFACE IMPORTED)
    set_target_properties(pliant::cholmod PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
      INTERFACE_LINK_LIBRARIES "${CHOLMOD_LIBRARY};${SUITESPARSECONFIG_LIBRARY}")
  endif()
endif()

# urdfdom (robot models)
find_package(urdfdom CONFIG QUIET)
pliant_require(urdfdom_FOUND "urdfdom" liburdfdom-dev)
if(NOT TARGET pliant::urdfdom)
  add_library(pliant::urdfdom INTERFACE IMPORTED)
  set_target_properties(pliant::urdfdom PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${urdfdom_INCLUDE_DIRS}"
    INTERFACE_LINK_LIBRARIES "${urdfdom_LIBRARIES}")
endif()

# TinyXML: urdfdom's own XML parser; we use it for line numbers in URDF error messages
find_path(TINYXML_INCLUDE_DIR tinyxml.h)
find_library(TINYXML_LIBRARY tinyxml)
set(_tinyxml_ok FALSE)
if(TINYXML_INCLUDE_DIR AND TINYXML_LIBRARY)
  set(_tinyxml_ok TRUE)
endif()
pliant_require(_tinyxml_ok "TinyXML" libtinyxml-dev)
if(NOT TARGET pliant::tinyxml)
  add_library(pliant::tinyxml INTERFACE IMPORTED)
  set_target_properties(pliant::tinyxml PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${TINYXML_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${TINYXML_LIBRARY}")
endif()

# assimp (surface meshes for display and collision-sphere fitting)
find_package(assimp CONFIG QUIET)
pliant_require(assimp_FOUND "assimp" libassimp-dev)

# Ipopt through pkg-config (Debian installs ipopt.pc under /usr/lib/pkgconfig).
find_package(PkgConfig QUIET)
set(_ipopt_ok FALSE)
if(PKG_CONFIG_FOUND)
  set(_pliant_old_pkg_path "$ENV{PKG_CONFIG_PATH}")
  set(ENV{PKG_CONFIG_PATH} "$ENV{PKG_CONFIG_PATH}:/usr/lib/pkgconfig:/usr/local/lib/pkgconfig")
  pkg_check_modules(IPOPT QUIET IMPORTED_TARGET ipopt)
  set(ENV{PKG_CONFIG_PATH} "${_pliant_old_pkg_path}")
  if(IPOPT_FOUND)
    set(_ipopt_ok TRUE)
  endif()
endif()
pliant_require(_ipopt_ok "Ipopt (found through pkg-config; needs pkg-config too)"
               "coinor-libipopt-dev pkg-config")
