#pragma once
// Every binding file includes this one header, so all translation units see the same casters.

#include <nanobind/eigen/dense.h>
#include <nanobind/eigen/sparse.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/map.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/vector.h>

#include <pliant/common/errors.hpp>
#include <pliant/common/types.hpp>

namespace nb = nanobind;
using namespace nb::literals;

namespace pliant::bindings {

void bind_mesh(nb::module_& m);
void bind_fem(nb::module_& m);
void bind_kinematics(nb::module_& m);
void bind_control(nb::module_& m);
void bind_stream(nb::module_& m);

}  // namespace pliant::bindings
