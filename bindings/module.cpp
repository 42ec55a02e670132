#include "common.hpp"

#include <pliant/common/config.hpp>

NB_MODULE(_core, m) {
  m.doc() = "pliant's compiled core: FEM statics, sensitivities and robot kinematics.";
  m.attr("__version__") = PLIANT_VERSION;
  m.attr("with_cholmod") = static_cast<bool>(PLIANT_WITH_CHOLMOD);
  // dependency order: meshes first, the FEM terms and solvers use them
  nb::module_ mesh = m.def_submodule("mesh", "Tetrahedral and surface meshes, generators.");
  pliant::bindings::bind_mesh(mesh);
  nb::module_ fem = m.def_submodule("fem", "Materials, energy terms and the statics solver.");
  pliant::bindings::bind_fem(fem);
  nb::module_ kin = m.def_submodule("kinematics", "URDF robot models, forward kinematics, Jacobians, collision spheres.");
  pliant::bindings::bind_kinematics(kin);
  nb::module_ control = m.def_submodule("control", "Scenes, sensitivities, objectives and optimizers over joint angles.");
  pliant::bindings::bind_control(control);
  nb::module_ stream = m.def_submodule("stream", "Streaming joint targets to the YuMi over ABB EGM.");
  pliant::bindings::bind_stream(stream);
}
