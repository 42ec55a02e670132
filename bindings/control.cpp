#include "common.hpp"

#include <pliant/control/centerline_target.hpp>
#include <pliant/control/interactive_controller.hpp>
#include <pliant/control/joint_path.hpp>
#include <pliant/control/clearance_barrier.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>
#include <pliant/control/smoothness.hpp>
#include <pliant/control/stability_barrier.hpp>
#include <pliant/control/user_term.hpp>

#include <nanobind/trampoline.h>

namespace pliant::bindings {
namespace {

MatX3 to_positions(const VecX& x) { return as_positions(x); }

// Python subclasses of UserTerm: every call into Python takes the GIL first, since the
// optimizers run with it released.
struct PyUserTerm : UserTerm {
  NB_TRAMPOLINE(UserTerm);
  double raw_value(const VecX& x, const VecX& theta) const override {
    nb::gil_scoped_acquire gil;
    NB_OVERRIDE_PURE_NAME("value", raw_value, x, theta);
  }
  std::pair<VecX, VecX> gradient(const VecX& x, const VecX& theta) const override {
    nb::gil_scoped_acquire gil;
    NB_OVERRIDE_PURE(gradient, x, theta);
  }
};

std::shared_ptr<const RobotModel> const_model(std::shared_ptr<RobotModel> m) { return m; }

// Python owns the controller: its destructor runs with the GIL held, while the thread may be
// waiting for the GIL inside a Python term. Release it while the thread is joined.
struct PyInteractiveController : InteractiveController {
  using InteractiveController::InteractiveController;
  ~PyInteractiveController() override {
    if (Py_IsInitialized() && PyGILState_Check()) {
      nb::gil_scoped_release release;
      stop();
    } else {
      stop();
    }
  }
};

// A copy of a term for another thread: terms keep workspaces and targets that the thread using
// them writes.
template <class Term>
auto copy_of() {
  return [](const Term& t) { return Term(t); };
}

// A scene method as a Python entry point that refuses to run while a controller drives the
// scene from its own thread (the solver's factorization and state are not shared).
template <typename Method>
struct Guarded;
template <typename R, typename... A>
struct Guarded<R (ShapeScene::*)(A...)> {
  template <R (ShapeScene::*M)(A...)>
  static auto wrap(const char* name) {
    return [name](ShapeScene& s, A... a) -> R {
      s.check_not_claimed(name);
      return (s.*M)(std::forward<A>(a)...);
    };
  }
};
#define PLIANT_GUARDED(method) Guarded<decltype(&ShapeScene::method)>::template wrap<&ShapeScene::method>(#method)

}  // namespace

void bind_control(nb::module_& m) {
  nb::class_<ShapeScene>(m, "ShapeScene",
                         "Robot + elastic object + grips + reference configuration theta0; statics x(theta),\n"
                         "the sensitivity dx/dtheta and the adjoint. Always holds a converged state:\n"
                         "a failed solve keeps the previous one.")
      .def("__init__",
           [](ShapeScene* self, std::shared_ptr<RobotModel> robot, std::shared_ptr<TetMesh> mesh,
              const Material& material, const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0,
              const StaticsOptions& options) {
             new (self) ShapeScene(const_model(std::move(robot)), std::move(mesh), material, gravity, grip_stiffness,
                                   theta0, options);
           },
           "robot"_a, "mesh"_a, "material"_a, "gravity"_a, "grip_stiffness"_a, "theta0"_a,
           "options"_a = StaticsOptions{})
      .def("__init__",
           [](ShapeScene* self, std::shared_ptr<RobotModel> robot, std::shared_ptr<TetMesh> mesh,
              const std::vector<Material>& materials, const Vec3& gravity, double grip_stiffness, ConstRef<VecX> theta0,
              const StaticsOptions& options) {
             new (self) ShapeScene(const_model(std::move(robot)), std::move(mesh), materials, gravity, grip_stiffness,
                                   theta0, options);
           },
           "robot"_a, "mesh"_a, "material"_a, "gravity"_a, "grip_stiffness"_a, "theta0"_a,
           "options"_a = StaticsOptions{}, "An object of several materials: one per region of the mesh.")
      .def_prop_ro("materials", &ShapeScene::materials, "One material per region of the mesh (a copy).")
      .def_prop_ro("region_names", [](const ShapeScene& s) { return s.mesh().region_names(); },
                   "The mesh's material regions ([] for one unnamed region).")
      .def("add_grip", PLIANT_GUARDED(add_grip), "name"_a, "link"_a, "nodes"_a,
           "Grip nodes (k,) with the link at theta0 (their rest positions are held there).")
      .def(
          "solve",
          [](ShapeScene& s, ConstRef<VecX> theta, bool continuation) {
            s.check_not_claimed("solve");
            // a configuration the robot cannot take has no meaning for the object it holds
            if (theta.size() == s.robot().nq() && theta.allFinite()) {
              const VecX lo = s.robot().lower_limits(), hi = s.robot().upper_limits();
              const std::vector<std::string> names = s.robot().coordinate_names();
              for (Index k = 0; k < theta.size(); ++k)
                if (theta[k] < lo[k] - 1e-9 || theta[k] > hi[k] + 1e-9)
                  throw_invalid("ShapeScene.solve: theta[", k, "] (", names[static_cast<size_t>(k)], ") = ", theta[k],
                                " rad is outside its limits [", lo[k], ", ", hi[k], "]");
            }
            return s.solve(theta, continuation);
          },
          "theta"_a, "continuation"_a = true, nb::call_guard<nb::gil_scoped_release>(),
           "Statics at theta (rad), warm-started; continuation=True retries a failure in 2, 4, 8, 16 steps.\n"
           "Returns a StaticsSummary; failure keeps the previous state.")
      .def("solve_reference", PLIANT_GUARDED(solve_reference), nb::call_guard<nb::gil_scoped_release>())
      .def(
          "solve_trial",
          [](ShapeScene& s, ConstRef<VecX> theta) {
            s.check_not_claimed("solve_trial");
            return s.solve_trial(theta);
          },
          "theta"_a, nb::call_guard<nb::gil_scoped_release>(),
          "An optimizer's trial point: solve(theta, False) without the factorization at the solution, so\n"
          "CONVERGED does not yet say the equilibrium is stable; check_stable() does.")
      .def("check_stable", PLIANT_GUARDED(check_stable), "adopt"_a = false, nb::call_guard<nb::gil_scoped_release>(),
           "Whether the current state is a stable equilibrium (the exact Hessian positive definite there).\n"
           "adopt=True, while solver.accept_adopted is set, may take the factorization made before the last\n"
           "Newton step instead (StaticsOptions.adopt_contraction).")
      .def(
          "solve_from_guess",
          [](ShapeScene& s, ConstRef<VecX> theta, ConstRef<MatX3> x_guess) {
            s.check_not_claimed("solve_from_guess");
            return s.solve_from_guess(theta, flatten(x_guess));
          },
          "theta"_a, "x_guess"_a, nb::call_guard<nb::gil_scoped_release>(),
          "Statics at theta (rad) with Newton started from x_guess ((n, 3), m), e.g. a coarser mesh's\n"
          "equilibrium interpolated onto this one; no continuation. Failure keeps the previous state.")
      .def(
          "set_state",
          [](ShapeScene& s, ConstRef<VecX> theta, ConstRef<MatX3> x) {
            s.check_not_claimed("set_state");
            const bool had_state = s.solved();
            const VecX old_theta = s.theta(), old_x = s.positions();
            s.set_state(theta, flatten(x));
            // a state to return to must be an equilibrium (one this scene or a copy of it reached);
            // anything else would be marked solved with forces nobody balanced
            const VecX g = s.problem().gradient(s.positions());
            double worst = 0.0;
            for (Index i = 0; i < g.size() / 3; ++i) worst = std::max(worst, g.segment<3>(3 * i).norm());
            const double tolerance = s.statics_options().relative_tolerance * s.problem().reference_force();
            if (worst > 10.0 * tolerance) {
              if (had_state) s.set_state(old_theta, old_x);
              throw_invalid("ShapeScene.set_state: the positions are not an equilibrium at theta (largest nodal "
                            "force ", worst, " N, statics tolerance ", tolerance, " N); use solve(theta) to find one");
            }
          },
          "theta"_a, "positions"_a,
          "Return exactly to an equilibrium (theta, x) this scene reached before (no solve); positions\n"
          "that are not an equilibrium at theta raise ValueError and leave the scene as it was.")
      .def_prop_ro("theta", &ShapeScene::theta)
      .def_prop_ro("theta0", &ShapeScene::theta0)
      .def_prop_ro("positions", [](const ShapeScene& s) { return to_positions(s.positions()); }, "(n, 3) m")
      .def_prop_ro("solved", &ShapeScene::solved)
      .def("sensitivity", PLIANT_GUARDED(sensitivity), nb::call_guard<nb::gil_scoped_release>(),
           "dx/dtheta (3n, nq): H^-1 dF/dtheta from the factorization at the solution.")
      .def("adjoint", PLIANT_GUARDED(adjoint), "g"_a, nb::call_guard<nb::gil_scoped_release>(),
           "(dF/dtheta)^T H^-1 g for g = dO/dx (3n,): the adjoint part of dO/dtheta.")
      .def(
          "path_derivatives",
          [](ShapeScene& s, ConstRef<VecX> dtheta, double h) {
            s.check_not_claimed("path_derivatives");
            EquilibriumPath p;
            {
              nb::gil_scoped_release release;
              p = s.path_derivatives(dtheta, h);
            }
            return nb::make_tuple(p.velocity, p.acceleration);
          },
          "dtheta"_a, "h"_a = 0.1,
          "(velocity, acceleration), flat (3n,): x(theta + t dtheta) = x + t velocity + t^2/2 acceleration\n"
          "+ O(t^3), from the factorization at the solution and central differences (step h in t) of the\n"
          "out-of-balance force along the first-order path; no statics solve.")
      .def("finite_difference_sensitivity", PLIANT_GUARDED(finite_difference_sensitivity), "h"_a = 1e-6,
           nb::call_guard<nb::gil_scoped_release>(), "Central differences of x(theta): 2 nq statics solves.")
      .def("follow", PLIANT_GUARDED(follow), "theta"_a, "max_piece"_a = 0.02, nb::call_guard<nb::gil_scoped_release>(),
           "Move to theta along the straight joint path by predictor-corrector continuation (pieces of at\n"
           "most max_piece rad); returns a PathStepSummary (reached, pieces, max_correction in m).")
      .def(
          "lowest_modes",
          [](ShapeScene& s, int count, int max_iterations, double tolerance) {
            s.check_not_claimed("lowest_modes");
            ModeOptions o;
            o.count = count;
            o.max_iterations = max_iterations;
            o.tolerance = tolerance;
            nb::gil_scoped_release release;
            return s.lowest_modes(o);
          },
          "count"_a = 1, "max_iterations"_a = 60, "tolerance"_a = 1e-8,
          "The softest modes of H v = lambda M v at the current state (lambda in 1/s^2).")
      .def("stability_margin", PLIANT_GUARDED(stability_margin), nb::call_guard<nb::gil_scoped_release>(),
           "lambda_min of H v = lambda M v at the current state (1/s^2): zero at buckling.")
      .def("find_equilibria", PLIANT_GUARDED(find_equilibria), "modes"_a = 3,
           "amplitudes"_a = std::vector<double>{0.01, 0.03, 0.1}, "distinct"_a = 1e-3,
           nb::call_guard<nb::gil_scoped_release>(),
           "Other stable equilibria at the current theta (perturbed along the softest modes and re-solved);\n"
           "the current state first. The scene's state is not changed.")
      .def("dof_masses", &ShapeScene::dof_masses, "(3n,) kg")
      .def_prop_ro("statics_solves", &ShapeScene::statics_solves)
      .def_prop_ro("factorizations", &ShapeScene::factorizations,
                   "numeric factorizations of the statics Hessian so far (solves and sensitivities)")
      .def_prop_ro("last_summary", &ShapeScene::last_summary)
      .def_prop_ro("grip_targets", [](const ShapeScene& s) { return s.grips().targets(); },
                   "(k, 3) the gripper-fixed points T_e(theta) l_i (m), in grip_nodes order.")
      .def_prop_ro("grip_nodes", [](const ShapeScene& s) { return s.grips().nodes(); })
      .def_prop_ro("grip_stiffness", [](const ShapeScene& s) { return s.grips().stiffness(); })
      .def("grip_names", [](const ShapeScene& s) {
        std::vector<std::string> out;
        for (const auto& g : s.grips().grips()) out.push_back(g.name);
        return out;
      })
      .def("grip_links", [](const ShapeScene& s) {
        std::vector<int> out;
        for (const auto& g : s.grips().grips()) out.push_back(g.link);
        return out;
      }, "link index of each grip, in grip_names order")
      .def("grip_node_sets", [](const ShapeScene& s) {
        std::vector<VecXi> out;
        for (const auto& g : s.grips().grips()) out.push_back(g.nodes);
        return out;
      })
      .def_prop_ro("problem", [](ShapeScene& s) -> StaticsProblem& { return s.problem(); }, nb::rv_policy::reference_internal)
      .def_prop_ro("solver", [](ShapeScene& s) -> StaticsSolver& { return s.solver(); }, nb::rv_policy::reference_internal)
      .def(
          "volume_ratios", [](ShapeScene& s) { return s.elastic().volume_ratios(s.positions()); },
          "(m,) J per element at the current state")
      .def(
          "twin",
          [](const ShapeScene& s) {
            s.check_not_claimed("twin");
            return s.twin();
          },
          "An independent scene with the same robot, object, parameters and grips, at this scene's state:\n"
          "e.g. one scene per observed pose in a calibration.")
      .def_prop_ro("parameters", &ShapeScene::parameters,
                   "The model parameters in use (a copy): each region's material, grip stiffness, grip offsets.")
      .def("set_parameters", PLIANT_GUARDED(set_parameters), "parameters"_a, nb::call_guard<nb::gil_scoped_release>(),
           "Change the model parameters and re-solve statics at the current theta (warm-started from the\n"
           "first-order prediction); a failure restores the previous parameters and state. Returns the\n"
           "StaticsSummary.")
      .def("parameter_names", &ShapeScene::parameter_names,
           "Names of parameter_sensitivity's columns: youngs_modulus, poisson_ratio, density (per region,\n"
           "youngs_modulus_<region> etc., when the mesh has several), grip_stiffness, grip_offset_<grip>_x/_y/_z\n"
           "per grip.")
      .def("parameter_force_jacobian", PLIANT_GUARDED(parameter_force_jacobian),
           nb::call_guard<nb::gil_scoped_release>(), "dF/dp (3n, 3 regions + 1 + 3 grips) at the current state, F = -dE/dx.")
      .def("parameter_sensitivity", PLIANT_GUARDED(parameter_sensitivity), nb::call_guard<nb::gil_scoped_release>(),
           "dx/dp = H^-1 dF/dp (3n, 3 regions + 1 + 3 grips) from the factorization at the solution; columns in\n"
           "parameter_names() order (Pa, 1, kg/m^3, N/m, m).")
      .def("finite_difference_parameter_sensitivity", PLIANT_GUARDED(finite_difference_parameter_sensitivity),
           "h"_a = 1e-6, nb::call_guard<nb::gil_scoped_release>(),
           "Central differences of x(p), each parameter stepped by h times its scale: 2 p statics solves.");

  nb::class_<SceneParameters>(m, "SceneParameters",
                              "A scene's model parameters (SI): a material (E, nu, rho) per region of the mesh,\n"
                              "grip stiffness K (N/m), and per grip a rigid offset (3,) in the gripper frame (m).")
      .def(nb::init<>())
      .def_prop_rw(
          "material",
          [](SceneParameters& p) -> Material& {
            if (p.materials.size() != 1)
              throw_invalid("SceneParameters.material: the object has ", p.materials.size(),
                            " material regions; use materials[k] (region order) instead");
            return p.materials.front();
          },
          [](SceneParameters& p, const Material& m) { p.materials.assign(std::max<size_t>(p.materials.size(), 1), m); },
          nb::rv_policy::reference_internal,
          "The material of an object of one region (editable in place). Setting it sets every region's.")
      .def_prop_rw(
          "materials", [](const SceneParameters& p) { return p.materials; },
          [](SceneParameters& p, const std::vector<Material>& m) { p.materials = m; },
          "One material per region of the mesh (a copy: assign the whole list to change it).")
      .def_rw("grip_stiffness", &SceneParameters::grip_stiffness, "K (N/m)")
      .def_rw("grip_offsets", &SceneParameters::grip_offsets, "one (3,) offset per grip (m, gripper frame)")
      .def("to_vector", &SceneParameters::to_vector,
           "[E, nu, rho (per region), K, offsets...] in parameter_names() order")
      .def_static("from_vector", &SceneParameters::from_vector, "vector"_a, "num_grips"_a, "num_regions"_a = 1)
      .def("validate", &SceneParameters::validate)
      .def("__repr__", [](const SceneParameters& p) {
        std::string offsets;
        for (const Vec3& o : p.grip_offsets)
          offsets += detail::concat(offsets.empty() ? "" : ", ", "[", o[0], ", ", o[1], ", ", o[2], "]");
        std::string materials;
        for (const Material& m : p.materials)
          materials += detail::concat(materials.empty() ? "" : "; ", "E=", m.youngs_modulus, ", nu=", m.poisson_ratio,
                                      ", rho=", m.density);
        return detail::concat("SceneParameters(", p.materials.size() > 1 ? "[" + materials + "]" : materials,
                              ", grip_stiffness=", p.grip_stiffness, ", grip_offsets=[", offsets, "])");
      });

  nb::class_<PathStepSummary>(m, "PathStepSummary")
      .def_ro("statics", &PathStepSummary::statics)
      .def_ro("pieces", &PathStepSummary::pieces)
      .def_ro("reached", &PathStepSummary::reached)
      .def_ro("max_correction", &PathStepSummary::max_correction, "m");
  nb::class_<ModeAnalysis>(m, "ModeAnalysis")
      .def_ro("positive_definite", &ModeAnalysis::positive_definite)
      .def_ro("converged", &ModeAnalysis::converged)
      .def_ro("iterations", &ModeAnalysis::iterations)
      .def_ro("eigenvalues", &ModeAnalysis::eigenvalues, "ascending, 1/s^2")
      .def_ro("modes", &ModeAnalysis::modes, "(3n, k), mass-normalised");
  nb::class_<Equilibrium>(m, "Equilibrium")
      .def_prop_ro("x", [](const Equilibrium& e) { return to_positions(e.x); }, "(n, 3) m")
      .def_ro("energy", &Equilibrium::energy, "J")
      .def_ro("margin", &Equilibrium::margin, "softest-mode eigenvalue (1/s^2)");

  nb::class_<ObjectiveTerm>(m, "ObjectiveTerm", "A term of a control objective O(x, theta); x flat (3n,), theta (nq,).")
      .def_prop_ro("name", &ObjectiveTerm::name)
      .def_prop_ro("depends_on_x", &ObjectiveTerm::depends_on_x)
      .def_prop_rw("weight", &ObjectiveTerm::weight, &ObjectiveTerm::set_weight)
      .def("value", &ObjectiveTerm::value, "x"_a, "theta"_a)
      .def(
          "gradients",
          [](const ObjectiveTerm& t, const VecX& x, const VecX& theta) {
            VecX gx = VecX::Zero(x.size()), gt = VecX::Zero(theta.size());
            t.add_gradient(x, theta, gx, gt);
            return std::make_pair(gx, gt);
          },
          "x"_a, "theta"_a, "(dO/dx, dO/dtheta)")
      .def_prop_ro("num_residuals", &ObjectiveTerm::num_residuals)
      .def(
          "residuals",
          [](const ObjectiveTerm& t, const VecX& x, const VecX& theta) {
            VecX r(t.num_residuals());
            t.residuals(x, theta, r);
            return r;
          },
          "x"_a, "theta"_a)
      .def(
          "residual_jacobian",
          [](const ObjectiveTerm& t, const VecX& x, const VecX& theta, ConstRef<MatX> S) {
            MatX J(t.num_residuals(), theta.size());
            t.residual_jacobian(x, theta, S, J);
            return J;
          },
          "x"_a, "theta"_a, "dx_dtheta"_a)
      .def(
          "theta_hessian",
          [](const ObjectiveTerm& t, const VecX& theta) {
            MatX H = MatX::Zero(theta.size(), theta.size());
            t.add_theta_hessian(theta, H);
            return H;
          },
          "theta"_a)
      .def(
          "target_distances",
          [](const ObjectiveTerm& t, const VecX& x) {
            std::vector<double> d;
            t.target_distances(x, d);
            return d;
          },
          "x"_a);

  nb::class_<NodeTargets, ObjectiveTerm>(m, "NodeTargets", "w/2 sum |x_i - x'_i|^2 over target nodes.")
      .def(nb::init<Index, ConstRef<VecXi>, ConstRef<MatX3>, double>(), "num_nodes"_a, "nodes"_a, "targets"_a,
           "weight"_a = 1.0)
      .def("set", &NodeTargets::set, "nodes"_a, "targets"_a)
      .def_prop_ro("nodes", &NodeTargets::nodes)
      .def_prop_ro("targets", &NodeTargets::targets)
      .def("__copy__", copy_of<NodeTargets>(), "an independent copy: its own workspace and targets");

  nb::class_<CenterlineTarget, ObjectiveTerm>(m, "CenterlineTarget",
                                              "w/2 sum |c_k(x) - gamma_k|^2: station centres toward a curve.")
      .def(nb::init<const TetMesh&, const Vec3&, int, double>(), "mesh"_a, "axis"_a, "num_stations"_a, "weight"_a = 1.0)
      .def("set_curve", &CenterlineTarget::set_curve, "points"_a)
      .def("set_station_targets", &CenterlineTarget::set_station_targets, "targets"_a)
      .def("clear", &CenterlineTarget::clear)
      .def_prop_ro("has_curve", &CenterlineTarget::has_curve)
      .def_prop_ro("num_stations", &CenterlineTarget::num_stations)
      .def_prop_ro("spacing", &CenterlineTarget::spacing)
      .def_prop_ro("rest_arc_lengths", &CenterlineTarget::rest_arc_lengths)
      .def("centers", [](const CenterlineTarget& c, ConstRef<MatX3> x) { return c.centers(flatten(x)); }, "positions"_a)
      .def_prop_ro("rest_centers", &CenterlineTarget::rest_centers)
      .def_prop_ro("station_targets", &CenterlineTarget::station_targets)
      .def("__copy__", copy_of<CenterlineTarget>(), "an independent copy: its own workspace and targets");

  nb::class_<Barrier>(m, "Barrier",
                      "One-sided C^2 barrier on g >= 0: zero for g >= activation, cubic over the first\n"
                      "`smoothing` of violation, then quadratic with curvature `stiffness`.")
      .def(nb::init<>())
      .def("__init__", [](Barrier* b, double k, double a, double e) { new (b) Barrier{k, a, e}; }, "stiffness"_a,
           "activation"_a, "smoothing"_a)
      .def_rw("stiffness", &Barrier::stiffness)
      .def_rw("activation", &Barrier::activation)
      .def_rw("smoothing", &Barrier::smoothing)
      .def("value", &Barrier::value, "g"_a)
      .def("derivative", &Barrier::derivative, "g"_a)
      .def("second_derivative", &Barrier::second_derivative, "g"_a);

  nb::class_<JointLimitBarrier, ObjectiveTerm>(m, "JointLimitBarrier", "Barriers on theta - lower and upper - theta.")
      .def(nb::init<ConstRef<VecX>, ConstRef<VecX>, const Barrier&>(), "lower"_a, "upper"_a,
           "barrier"_a = JointLimitBarrier::default_barrier())
      .def_static("default_barrier", &JointLimitBarrier::default_barrier)
      .def("margins", &JointLimitBarrier::margins, "theta"_a)
      .def_prop_ro("barrier", &JointLimitBarrier::barrier)
      .def("__copy__", copy_of<JointLimitBarrier>(), "an independent copy: its own workspace and targets");

  nb::class_<CollisionBarrier, ObjectiveTerm>(m, "CollisionBarrier", "Barriers on the sphere-pair distances.")
      .def("__init__",
           [](CollisionBarrier* self, std::shared_ptr<RobotModel> robot, std::shared_ptr<CollisionModel> c,
              const Barrier& b) { new (self) CollisionBarrier(const_model(std::move(robot)), std::move(c), b); },
           "robot"_a, "collision"_a, "barrier"_a = CollisionBarrier::default_barrier())
      .def_static("default_barrier", &CollisionBarrier::default_barrier)
      .def("distances", &CollisionBarrier::distances, "theta"_a)
      .def_prop_ro("barrier", &CollisionBarrier::barrier)
      .def("__copy__", copy_of<CollisionBarrier>(), "an independent copy: its own workspace and targets");

  nb::class_<ClearanceBarrier, ObjectiveTerm>(
      m, "ClearanceBarrier",
      "Barriers keeping the object's nodes out of the robot's collision spheres, except the spheres of the grip links' bodies.")
      .def("__init__",
           [](ClearanceBarrier* self, std::shared_ptr<RobotModel> robot, std::shared_ptr<CollisionModel> c,
              ConstRef<VecXi> nodes, Index num_nodes, const std::vector<int>& grip_links, const Barrier& b) {
             new (self) ClearanceBarrier(const_model(std::move(robot)), std::move(c), nodes, num_nodes, grip_links, b);
           },
           "robot"_a, "collision"_a, "nodes"_a, "num_nodes"_a, "grip_links"_a,
           "barrier"_a = ClearanceBarrier::default_barrier())
      .def_static("default_barrier", &ClearanceBarrier::default_barrier)
      .def(
          "clearance",
          [](const ClearanceBarrier& b, const VecX& x, const VecX& theta) {
            const Clearance c = b.clearance(x, theta);
            return std::make_tuple(c.distance, c.node, c.link);
          },
          "x"_a, "theta"_a,
          "(distance (m), node, link) of the closest checked node-sphere pair; (1e300, -1, -1) when none is checked.")
      .def_prop_ro("nodes", &ClearanceBarrier::nodes)
      .def_prop_ro("barrier", &ClearanceBarrier::barrier)
      .def("__copy__", copy_of<ClearanceBarrier>(), "an independent copy: its own workspace and targets");

  nb::class_<StabilityBarrier, ObjectiveTerm>(
      m, "StabilityBarrier",
      "Barrier on the stability margin lambda_min >= threshold (1/s^2), at the scene's current state.")
      .def(nb::init<std::shared_ptr<ShapeScene>, double, double>(), "scene"_a, "threshold"_a, "stiffness"_a)
      .def("margin", &StabilityBarrier::margin, "x"_a, nb::call_guard<nb::gil_scoped_release>())
      .def("active", &StabilityBarrier::active, "x"_a, nb::call_guard<nb::gil_scoped_release>())
      .def_prop_ro("barrier", &StabilityBarrier::barrier)
      .def("__copy__", copy_of<StabilityBarrier>(), "an independent copy: its own workspace and targets");

  nb::class_<Smoothness, ObjectiveTerm>(m, "Smoothness", "w/2 |theta - reference|^2")
      .def(nb::init<ConstRef<VecX>, double>(), "reference"_a, "weight"_a)
      .def("set_reference", &Smoothness::set_reference, "reference"_a)
      .def_prop_ro("reference", &Smoothness::reference)
      .def("__copy__", copy_of<Smoothness>(), "an independent copy: its own workspace and targets");

  nb::class_<UserTerm, ObjectiveTerm, PyUserTerm>(
      m, "UserTerm",
      "Subclass in Python: call super().__init__(name, depends_on_x) and implement value(x, theta) -> float\n"
      "and gradient(x, theta) -> (dO/dx, dO/dtheta) (x flat (3n,) in m, theta (nq,) in rad), unweighted.\n"
      "Called from the C++ optimizers (with the GIL taken for each call). A user term has no residual\n"
      "form, so Gauss-Newton sees only its gradient: prefer lbfgs or bfgs when it dominates.")
      .def(nb::init<std::string, bool>(), "name"_a = "user_term", "depends_on_x"_a = true)
      .def("gradient", &UserTerm::gradient, "x"_a, "theta"_a);

  nb::class_<Objective>(m, "Objective", "A weighted sum of ObjectiveTerms.")
      .def(nb::init<>())
      .def("add_term", &Objective::add_term, "term"_a)
      .def("remove_term", &Objective::remove_term, "term"_a)
      .def_prop_ro("terms", &Objective::terms)
      .def("value", &Objective::value, "x"_a, "theta"_a)
      .def(
          "gradients",
          [](const Objective& o, const VecX& x, const VecX& theta) {
            VecX gx, gt;
            o.gradient(x, theta, gx, gt);
            return std::make_pair(gx, gt);
          },
          "x"_a, "theta"_a)
      .def("residuals", &Objective::residuals, "x"_a, "theta"_a)
      .def("mean_target_error", &Objective::mean_target_error, "x"_a, "Mean target distance (m).")
      .def("target_distances", &Objective::target_distances, "x"_a);

  nb::enum_<OptimizerMethod>(m, "OptimizerMethod")
      .value("BFGS", OptimizerMethod::BFGS)
      .value("LBFGS", OptimizerMethod::LBFGS)
      .value("GAUSS_NEWTON", OptimizerMethod::GAUSS_NEWTON)
      .value("IPOPT", OptimizerMethod::IPOPT);
  m.def("optimizer_method_from_string", &optimizer_method_from_string, "name"_a);

  nb::enum_<OptimizerStatus>(m, "OptimizerStatus")
      .value("CONVERGED", OptimizerStatus::CONVERGED)
      .value("MAX_ITERATIONS", OptimizerStatus::MAX_ITERATIONS)
      .value("TIME_LIMIT", OptimizerStatus::TIME_LIMIT)
      .value("LINE_SEARCH_FAILED", OptimizerStatus::LINE_SEARCH_FAILED)
      .value("PHYSICS_CHECK_FAILED", OptimizerStatus::PHYSICS_CHECK_FAILED)
      .value("STATICS_FAILED", OptimizerStatus::STATICS_FAILED)
      .value("FAILED", OptimizerStatus::FAILED);

  nb::class_<OptimizerOptions>(m, "OptimizerOptions")
      .def(nb::init<>())
      .def_rw("method", &OptimizerOptions::method)
      .def_rw("max_iterations", &OptimizerOptions::max_iterations)
      .def_rw("gradient_tolerance", &OptimizerOptions::gradient_tolerance)
      .def_rw("relative_tolerance", &OptimizerOptions::relative_tolerance)
      .def_rw("error_tolerance", &OptimizerOptions::error_tolerance, "stop below this mean target error (m)")
      .def_rw("time_limit", &OptimizerOptions::time_limit, "seconds")
      .def_rw("max_step", &OptimizerOptions::max_step, "largest joint change per iteration (rad)")
      .def_rw("lbfgs_memory", &OptimizerOptions::lbfgs_memory)
      .def_rw("max_line_search_steps", &OptimizerOptions::max_line_search_steps)
      .def_rw("armijo", &OptimizerOptions::armijo)
      .def_rw("initial_damping", &OptimizerOptions::initial_damping)
      .def_rw("geodesic_acceleration", &OptimizerOptions::geodesic_acceleration,
              "Levenberg-Marquardt's steps corrected for the residuals' curvature along them")
      .def_rw("max_acceleration_ratio", &OptimizerOptions::max_acceleration_ratio,
              "largest 2 |a| / |v| the correction is taken at")
      .def(
          "validate",
          [](const OptimizerOptions& o) {
            std::string why;
            if (!o.is_valid(&why)) throw std::invalid_argument("OptimizerOptions: " + why);
          },
          "raise ValueError naming the first field out of range");

  nb::class_<HistoryEntry>(m, "HistoryEntry")
      .def_ro("time", &HistoryEntry::time)
      .def_ro("error", &HistoryEntry::error)
      .def_ro("objective", &HistoryEntry::objective);

  nb::class_<OptimizationResult>(m, "OptimizationResult")
      .def_ro("theta", &OptimizationResult::theta)
      .def_prop_ro("x", [](const OptimizationResult& r) { return to_positions(r.x); }, "(n, 3) m")
      .def_ro("objective", &OptimizationResult::objective)
      .def_ro("mean_error", &OptimizationResult::mean_error, "m")
      .def_prop_ro("mean_error_mm", &OptimizationResult::mean_error_mm)
      .def_ro("iterations", &OptimizationResult::iterations)
      .def_ro("statics_solves", &OptimizationResult::statics_solves)
      .def_ro("factorizations", &OptimizationResult::factorizations,
              "numeric factorizations of the statics Hessian (solves and sensitivities)")
      .def_ro("wall_time", &OptimizationResult::wall_time, "seconds")
      .def_ro("status", &OptimizationResult::status)
      .def_ro("message", &OptimizationResult::message)
      .def_ro("history", &OptimizationResult::history)
      .def("brief_report", &OptimizationResult::brief_report)
      .def(
          "fail_physics_check",
          [](OptimizationResult& r, const std::string& why) {
            r.status = OptimizerStatus::PHYSICS_CHECK_FAILED;
            r.message = r.message.empty() ? why : why + "; " + r.message;
          },
          "why"_a, "a converged result whose state fails the physics check: status PHYSICS_CHECK_FAILED, why in message")
      .def("__repr__", [](const OptimizationResult& r) { return "OptimizationResult(" + r.brief_report() + ")"; });

  m.def(
      "minimize",
      [](ShapeScene& scene, const Objective& objective, ConstRef<VecX> theta_start, const OptimizerOptions& options) {
        nb::gil_scoped_release release;
        ReducedProblem problem(scene, objective);
        return minimize(problem, theta_start, options);
      },
      "scene"_a, "objective"_a, "theta_start"_a, "options"_a = OptimizerOptions{},
      "Minimise O(x(theta), theta) from theta_start; returns an OptimizationResult.");
  nb::class_<PathLimits>(m, "PathLimits",
                        "Per-joint velocity (rad/s) and acceleration (rad/s^2) limits of a published joint path.")
      .def(nb::init<>())
      .def("__init__", [](PathLimits* p, ConstRef<VecX> v, ConstRef<VecX> a) { new (p) PathLimits{v, a}; },
           "max_velocity"_a, "max_acceleration"_a)
      .def_static("from_robot", &PathLimits::from_robot, "robot"_a, "velocity_scale"_a = kDefaultVelocityScale,
                  "ramp_time"_a = kDefaultRampTime,
                  "velocity_scale x the robot's hardware velocity limits, reached in ramp_time seconds\n"
                  "(the EGM streamer's defaults).")
      .def("validate", &PathLimits::validate, "robot"_a)
      .def_rw("max_velocity", &PathLimits::max_velocity)
      .def_rw("max_acceleration", &PathLimits::max_acceleration);
  m.attr("DEFAULT_VELOCITY_SCALE") = kDefaultVelocityScale;
  m.attr("DEFAULT_RAMP_TIME") = kDefaultRampTime;

  nb::class_<JointPath>(m, "JointPath",
                        "Discrete time-optimal joint motion toward a goal within velocity and acceleration limits.")
      .def(nb::init<const PathLimits&, ConstRef<VecX>, ConstRef<VecX>, double>(), "limits"_a, "lower"_a, "upper"_a,
           "cycle_time"_a)
      .def("reset", &JointPath::reset, "position"_a)
      .def("advance", &JointPath::advance, "goal"_a, "cycles"_a)
      .def("brake", &JointPath::brake, "cycles"_a)
      .def_prop_ro("position", &JointPath::position)
      .def_prop_ro("velocity", &JointPath::velocity)
      .def_prop_ro("at_rest", &JointPath::at_rest)
      .def("arrived", &JointPath::arrived, "goal"_a)
      .def("time_to_arrive", &JointPath::time_to_arrive, "goal"_a, "max_seconds"_a = 60.0);

  nb::class_<ControllerOptions>(m, "ControllerOptions")
      .def(nb::init<>())
      .def_rw("optimizer", &ControllerOptions::optimizer)
      .def_rw("path_limits", &ControllerOptions::path_limits, "empty: PathLimits.from_robot(robot)")
      .def_rw("path_cycle", &ControllerOptions::path_cycle, "seconds per cycle of the published path")
      .def_rw("lead_time", &ControllerOptions::lead_time,
              "the optimizer's point stays within this many seconds of full-speed path motion")
      .def_rw("continuation_step", &ControllerOptions::continuation_step, "rad per continuation piece along the path")
      .def_rw("clock_rate", &ControllerOptions::clock_rate, "controller seconds per wall-clock second")
      .def_rw("target_tolerance", &ControllerOptions::target_tolerance, "mean error (m) counted as met")
      .def_rw("regularization", &ControllerOptions::regularization,
              "w (m^2/rad^2) of w/2 |theta - theta_edit|^2: unconstrained joints stay put")
      .def_rw("snap_tolerance", &ControllerOptions::snap_tolerance, "m: a larger jump off the prediction is a snap-through")
      .def_rw("stability_period", &ControllerOptions::stability_period,
              "controller seconds between stability-margin evaluations (0: every sample, < 0: never)")
      .def_rw("path_memory", &ControllerOptions::path_memory, "path points remembered for restore to retrace")
      .def_rw("idle_wait", &ControllerOptions::idle_wait, "seconds")
      .def_rw("history_limit", &ControllerOptions::history_limit)
      .def_rw("stall_window", &ControllerOptions::stall_window,
              "s of unhindered steps over which too little progress ends the optimization (0: never)")
      .def_rw("stall_fraction", &ControllerOptions::stall_fraction, "objective decrease, relative")
      .def_rw("stall_error", &ControllerOptions::stall_error, "mean target error decrease (m)")
      .def_rw("interrupt_after", &ControllerOptions::interrupt_after,
              "seconds a step may still run after the targets changed before it is given up");

  nb::enum_<ControlStatus>(m, "ControlStatus")
      .value("IDLE", ControlStatus::IDLE)
      .value("WORKING", ControlStatus::WORKING)
      .value("CONVERGED", ControlStatus::CONVERGED)
      .value("BEST_REACHABLE", ControlStatus::BEST_REACHABLE)
      .value("FAILED", ControlStatus::FAILED)
      .def_prop_ro("word", [](ControlStatus s) { return to_string(s); }, "the status as the GUI and CSVs write it");
  nb::enum_<ActiveConstraint>(m, "ActiveConstraint")
      .value("NONE", ActiveConstraint::NONE)
      .value("REACH", ActiveConstraint::REACH)
      .value("JOINT_LIMIT", ActiveConstraint::JOINT_LIMIT)
      .value("COLLISION", ActiveConstraint::COLLISION)
      .value("STABILITY", ActiveConstraint::STABILITY)
      .value("BRANCH", ActiveConstraint::BRANCH)
      .def_prop_ro("word", [](ActiveConstraint c) { return to_string(c); });

  nb::class_<ControllerState>(m, "ControllerState")
      .def_ro("theta", &ControllerState::theta,
              "published joints (rad): the sample of the path (the path the robot follows) where x was solved")
      .def_ro("velocity", &ControllerState::velocity, "rad/s of the path at that sample")
      .def_ro("goal", &ControllerState::goal,
              "where the path heads (rad): the optimizer's point, or the next point of a restore's way back")
      .def_prop_ro("x", [](const ControllerState& s) { return to_positions(s.x); }, "(n, 3) m, equilibrium along the path")
      .def_ro("error", &ControllerState::error, "mean target error (m) at x")
      .def_ro("objective", &ControllerState::objective)
      .def_ro("stability_margin", &ControllerState::stability_margin, "softest-mode eigenvalue at x (1/s^2)")
      .def_ro("iterations", &ControllerState::iterations)
      .def_ro("statics_solves", &ControllerState::statics_solves)
      .def_ro("time", &ControllerState::time, "controller seconds at which the path was at theta")
      .def_ro("status", &ControllerState::status)
      .def_ro("active_constraint", &ControllerState::active_constraint)
      .def_ro("branch_blocked", &ControllerState::branch_blocked,
              "settled on the path's branch after arrivals on others gained nothing")
      .def_ro("status_text", &ControllerState::status_text)
      .def_ro("moving", &ControllerState::moving)
      .def_ro("target_version", &ControllerState::target_version)
      .def_ro("interrupted_steps", &ControllerState::interrupted_steps,
              "steps given up because the targets changed while they ran long")
      .def_ro("snap_throughs", &ControllerState::snap_throughs)
      .def_ro("last_snap_time", &ControllerState::last_snap_time)
      .def_ro("last_snap_size", &ControllerState::last_snap_size, "m")
      .def_ro("path_failures", &ControllerState::path_failures)
      .def_ro("retraced_returns", &ControllerState::retraced_returns,
              "restores that retraced the robot's path because the straight way would snap")
      .def_ro("unplanned_returns", &ControllerState::unplanned_returns,
              "restores for which no simulated way back ended on the state returned to")
      .def_ro("planning", &ControllerState::planning,
              "a restore's way back is being planned (the path holds meanwhile)")
      .def_ro("parameters_version", &ControllerState::parameters_version,
              "model parameter updates applied (set_parameters)")
      .def_ro("parameters_error", &ControllerState::parameters_error,
              "why the last parameter update was refused (the previous parameters kept), empty if applied");

  nb::class_<PyInteractiveController>(m, "InteractiveController",
                                      "Optimizer iterations in a background C++ thread while targets change.")
      .def("__init__",
           [](PyInteractiveController* self, std::shared_ptr<ShapeScene> scene,
              std::vector<std::shared_ptr<ObjectiveTerm>> terms, std::shared_ptr<CenterlineTarget> centerline,
              const ControllerOptions& options) {
             new (self) PyInteractiveController(std::move(scene), std::move(terms), std::move(centerline), options);
           },
           "scene"_a, "extra_terms"_a, "centerline"_a.none(), "options"_a)
      .def("start", &InteractiveController::start)
      .def("stop", &InteractiveController::stop, nb::call_guard<nb::gil_scoped_release>())
      .def_prop_ro("running", &InteractiveController::running)
      .def("set_target", &InteractiveController::set_target, "node"_a, "target"_a)
      .def("set_targets", &InteractiveController::set_targets, "nodes"_a, "targets"_a)
      .def("remove_target", &InteractiveController::remove_target, "node"_a)
      .def("clear_targets", &InteractiveController::clear_targets)
      .def("set_centerline", &InteractiveController::set_centerline, "curve"_a)
      .def("state", &InteractiveController::state, nb::call_guard<nb::gil_scoped_release>())
      .def("history", &InteractiveController::history, nb::call_guard<nb::gil_scoped_release>())
      .def("restore", &InteractiveController::restore, "theta"_a, "x"_a, "nodes"_a, "targets"_a, "centerline"_a,
           "settled"_a = false, "branch_blocked"_a = false)
      .def("set_parameters", &InteractiveController::set_parameters, "parameters"_a, "observed_theta"_a = VecX(),
           "observed_x"_a = VecX(),
           "Stage new model parameters (applied between iterations: the object re-solved at the published\n"
           "joints, the optimizer restarted from there); state.parameters_version counts those applied.\n"
           "observed_x (3n, m), the equilibrium the real object was seen in at observed_theta: the object is\n"
           "then re-solved from it, onto the branch the real object is on.")
      .def_prop_ro("parameters_staged", &InteractiveController::parameters_staged)
      .def("published_twin", &InteractiveController::published_twin, "timeout"_a = 30.0,
           nb::call_guard<nb::gil_scoped_release>(),
           "An independent scene at the published state (joints, equilibrium, parameters), made by the\n"
           "controller's thread between iterations: safe while it runs.")
      .def("wait_settled", &InteractiveController::wait_settled, "timeout"_a,
           nb::call_guard<nb::gil_scoped_release>())
      .def_prop_ro("path_limits", &InteractiveController::path_limits)
      .def_prop_ro("target_version", &InteractiveController::target_version)
      .def_prop_ro("settled", &InteractiveController::settled, nb::call_guard<nb::gil_scoped_release>())
      .def("last_error", &InteractiveController::last_error, nb::call_guard<nb::gil_scoped_release>());

  m.def(
      "reduced_value_and_gradient",
      [](ShapeScene& scene, const Objective& objective, ConstRef<VecX> theta) {
        nb::gil_scoped_release release;
        ReducedProblem problem(scene, objective);
        double f = 0.0;
        VecX g;
        if (!problem.evaluate(theta, &f, &g)) throw std::runtime_error("statics failed at theta: " + scene.last_summary().brief_report());
        return std::make_pair(f, g);
      },
      "scene"_a, "objective"_a, "theta"_a, "O(x(theta), theta) and its total gradient (adjoint).");
}

}  // namespace pliant::bindings
