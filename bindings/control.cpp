#include "common.hpp"

#include <pliant/control/centerline_target.hpp>
#include <pliant/control/interactive_controller.hpp>
#include <pliant/control/collision_barrier.hpp>
#include <pliant/control/joint_limit_barrier.hpp>
#include <pliant/control/node_targets.hpp>
#include <pliant/control/optimizer.hpp>
#include <pliant/control/smoothness.hpp>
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
      .def("add_grip", &ShapeScene::add_grip, "name"_a, "link"_a, "nodes"_a,
           "Grip nodes (k,) with the link at theta0 (their rest positions are held there).")
      .def("solve", &ShapeScene::solve, "theta"_a, "continuation"_a = true, nb::call_guard<nb::gil_scoped_release>(),
           "Statics at theta (rad), warm-started; continuation=True retries a failure in 2, 4, 8, 16 steps.\n"
           "Returns a StaticsSummary; failure keeps the previous state.")
      .def("solve_reference", &ShapeScene::solve_reference, nb::call_guard<nb::gil_scoped_release>())
      .def(
          "set_state", [](ShapeScene& s, ConstRef<VecX> theta, ConstRef<MatX3> x) { s.set_state(theta, flatten(x)); },
          "theta"_a, "positions"_a,
          "Return exactly to an equilibrium (theta, x) this scene reached before (no solve).")
      .def_prop_ro("theta", &ShapeScene::theta)
      .def_prop_ro("theta0", &ShapeScene::theta0)
      .def_prop_ro("positions", [](const ShapeScene& s) { return to_positions(s.positions()); }, "(n, 3) m")
      .def_prop_ro("solved", &ShapeScene::solved)
      .def("sensitivity", &ShapeScene::sensitivity, nb::call_guard<nb::gil_scoped_release>(),
           "dx/dtheta (3n, nq): H^-1 dF/dtheta from the factorization at the solution.")
      .def("adjoint", &ShapeScene::adjoint, "g"_a, nb::call_guard<nb::gil_scoped_release>(),
           "(dF/dtheta)^T H^-1 g for g = dO/dx (3n,): the adjoint part of dO/dtheta.")
      .def("finite_difference_sensitivity", &ShapeScene::finite_difference_sensitivity, "h"_a = 1e-6,
           nb::call_guard<nb::gil_scoped_release>(), "Central differences of x(theta): 2 nq statics solves.")
      .def_prop_ro("statics_solves", &ShapeScene::statics_solves)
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
      .def("grip_node_sets", [](const ShapeScene& s) {
        std::vector<VecXi> out;
        for (const auto& g : s.grips().grips()) out.push_back(g.nodes);
        return out;
      })
      .def_prop_ro("problem", [](ShapeScene& s) -> StaticsProblem& { return s.problem(); }, nb::rv_policy::reference_internal)
      .def_prop_ro("solver", [](ShapeScene& s) -> StaticsSolver& { return s.solver(); }, nb::rv_policy::reference_internal)
      .def(
          "volume_ratios", [](ShapeScene& s) { return s.elastic().volume_ratios(s.positions()); },
          "(m,) J per element at the current state");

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
      .def_prop_ro("targets", &NodeTargets::targets);

  nb::class_<CenterlineTarget, ObjectiveTerm>(m, "CenterlineTarget",
                                              "w/2 sum |c_k(x) - gamma_k|^2: station centres toward a curve.")
      .def(nb::init<const TetMesh&, const Vec3&, int, double>(), "mesh"_a, "axis"_a, "num_stations"_a, "weight"_a = 1.0)
      .def("set_curve", &CenterlineTarget::set_curve, "points"_a)
      .def("set_station_targets", &CenterlineTarget::set_station_targets, "targets"_a)
      .def("clear", &CenterlineTarget::clear)
      .def_prop_ro("has_curve", &CenterlineTarget::has_curve)
      .def_prop_ro("num_stations", &CenterlineTarget::num_stations)
      .def_prop_ro("spacing", &CenterlineTarget::spacing)
      .def("centers", [](const CenterlineTarget& c, ConstRef<MatX3> x) { return c.centers(flatten(x)); }, "positions"_a)
      .def_prop_ro("rest_centers", &CenterlineTarget::rest_centers)
      .def_prop_ro("station_targets", &CenterlineTarget::station_targets);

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
      .def_prop_ro("barrier", &JointLimitBarrier::barrier);

  nb::class_<CollisionBarrier, ObjectiveTerm>(m, "CollisionBarrier", "Barriers on the sphere-pair distances.")
      .def("__init__",
           [](CollisionBarrier* self, std::shared_ptr<RobotModel> robot, std::shared_ptr<CollisionModel> c,
              const Barrier& b) { new (self) CollisionBarrier(const_model(std::move(robot)), std::move(c), b); },
           "robot"_a, "collision"_a, "barrier"_a = CollisionBarrier::default_barrier())
      .def_static("default_barrier", &CollisionBarrier::default_barrier)
      .def("distances", &CollisionBarrier::distances, "theta"_a)
      .def_prop_ro("barrier", &CollisionBarrier::barrier);

  nb::class_<Smoothness, ObjectiveTerm>(m, "Smoothness", "w/2 |theta - reference|^2")
      .def(nb::init<ConstRef<VecX>, double>(), "reference"_a, "weight"_a)
      .def("set_reference", &Smoothness::set_reference, "reference"_a)
      .def_prop_ro("reference", &Smoothness::reference);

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
      .def_rw("initial_damping", &OptimizerOptions::initial_damping);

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
      .def_ro("wall_time", &OptimizationResult::wall_time, "seconds")
      .def_ro("status", &OptimizationResult::status)
      .def_ro("message", &OptimizationResult::message)
      .def_ro("history", &OptimizationResult::history)
      .def("brief_report", &OptimizationResult::brief_report)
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
  nb::class_<ControllerOptions>(m, "ControllerOptions")
      .def(nb::init<>())
      .def_rw("optimizer", &ControllerOptions::optimizer)
      .def_rw("smoothness_weight", &ControllerOptions::smoothness_weight)
      .def_rw("idle_wait", &ControllerOptions::idle_wait, "seconds")
      .def_rw("history_limit", &ControllerOptions::history_limit)
      .def_rw("interrupt_after", &ControllerOptions::interrupt_after,
              "seconds a step may still run after the targets changed before it is given up");

  nb::class_<ControllerState>(m, "ControllerState")
      .def_ro("theta", &ControllerState::theta)
      .def_prop_ro("x", [](const ControllerState& s) { return to_positions(s.x); }, "(n, 3) m")
      .def_ro("error", &ControllerState::error, "mean target error (m)")
      .def_ro("objective", &ControllerState::objective)
      .def_ro("iterations", &ControllerState::iterations)
      .def_ro("statics_solves", &ControllerState::statics_solves)
      .def_ro("time", &ControllerState::time)
      .def_ro("converged", &ControllerState::converged)
      .def_ro("target_version", &ControllerState::target_version)
      .def_ro("interrupted_steps", &ControllerState::interrupted_steps,
              "steps given up because the targets changed while they ran long");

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
      .def("wait_converged", &InteractiveController::wait_converged, "timeout"_a,
           nb::call_guard<nb::gil_scoped_release>())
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
