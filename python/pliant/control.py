"""Shape control: objectives over the equilibrium x(theta) and optimizers over the joint angles.

A :class:`~pliant.scenes.Scene` gives x(theta) and its sensitivity; objective terms measure how
far the object is from what the user wants (node targets, a centre-line) plus soft barriers for
joint limits and self-collision; :func:`minimize` finds the joint angles. Units: m, rad, s.
"""

from __future__ import annotations

import atexit
import copy
import dataclasses
import threading
import time
import weakref

import numpy as np

from ._core import control as _ctl

ShapeScene = _ctl.ShapeScene
SceneParameters = _ctl.SceneParameters
ObjectiveTerm = _ctl.ObjectiveTerm
NodeTargets = _ctl.NodeTargets
CenterlineTarget = _ctl.CenterlineTarget
JointLimitBarrier = _ctl.JointLimitBarrier
CollisionBarrier = _ctl.CollisionBarrier
ClearanceBarrier = _ctl.ClearanceBarrier
Smoothness = _ctl.Smoothness
StabilityBarrier = _ctl.StabilityBarrier
UserTerm = _ctl.UserTerm
Barrier = _ctl.Barrier
OptimizerOptions = _ctl.OptimizerOptions
OptimizerMethod = _ctl.OptimizerMethod
OptimizerStatus = _ctl.OptimizerStatus
OptimizationResult = _ctl.OptimizationResult

METHODS = ("lbfgs", "bfgs", "gauss_newton", "ipopt")

# A Python term held by a C++ object (an Objective, a controller's thread) is an edge the garbage
# collector cannot see: a term class defined in a module that also holds the objective keeps
# that module's globals, and with them every scene and controller, alive past the interpreter's
# end (nanobind then reports them as leaked). The holders are released before modules go down.
_holders_of_python_terms: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _release_python_terms() -> None:
    for holder in list(_holders_of_python_terms):
        holder._release_python_terms()


class Objective(_ctl.Objective):
    __doc__ = _ctl.Objective.__doc__

    def add_term(self, term: ObjectiveTerm) -> None:
        super().add_term(term)
        if isinstance(term, UserTerm):
            _holders_of_python_terms.add(self)

    def _release_python_terms(self) -> None:
        for term in self.terms:
            if isinstance(term, UserTerm):
                self.remove_term(term)

__all__ = [
    "ShapeScene", "SceneParameters", "ObjectiveTerm", "NodeTargets", "CenterlineTarget", "JointLimitBarrier", "CollisionBarrier", "ClearanceBarrier",
    "Smoothness", "StabilityBarrier", "UserTerm", "Objective", "Barrier", "OptimizerOptions", "OptimizerMethod", "OptimizerStatus",
    "OptimizationResult", "minimize", "minimize_coarse_to_fine", "CoarseToFineResult", "make_options", "METHODS", "Controller", "ControllerFailed", "PathLimits", "JointPath",
    "ControlStatus", "ActiveConstraint", "path_limits", "softest_frequency", "time_to_1_percent", "start_mismatch", "START_TOLERANCE", "DEFAULT_VELOCITY_SCALE", "DEFAULT_RAMP_TIME",
]


def make_options(method: str = "lbfgs", **options) -> OptimizerOptions:
    """OptimizerOptions for ``method`` (one of METHODS) with any field set by keyword, e.g.
    ``make_options("bfgs", max_iterations=50, error_tolerance=1e-4)``."""
    o = OptimizerOptions()
    o.method = _ctl.optimizer_method_from_string(method)
    for key, value in options.items():
        if not hasattr(o, key):
            raise ValueError(f"unknown optimizer option {key!r}; options: {', '.join(n for n in dir(o) if not n.startswith('_'))}")
        try:
            setattr(o, key, value)
        except TypeError:
            raise ValueError(f"optimizer option {key!r}: {value!r} has the wrong type") from None
    o.validate()
    return o


def minimize(scene, objective: Objective, theta_start=None, method: str = "gauss_newton", **options) -> OptimizationResult:
    """Minimise ``objective`` over the joint angles from ``theta_start`` (default: the scene's
    current configuration). ``scene`` is a :class:`pliant.scenes.Scene` or a ShapeScene.

    ``method``: "gauss_newton" (Levenberg-Marquardt on the sensitivity Jacobian with geodesic
    acceleration, see OptimizerOptions.geodesic_acceleration; the default and
    the fastest on the centre-line case), "lbfgs" / "bfgs" (the paper's quasi-Newton; with
    least-squares terms on a structured model, Gauss-Newton's matrix at each iterate plus a
    secant model of the rest, which keeps them within 1.5x of LM near buckling and on par with
    it on node targets), or "ipopt" (joint limits and collisions as hard constraints).
    ``options`` set OptimizerOptions fields.

    For a Scene, a CONVERGED result is also checked physically (:meth:`pliant.scenes.Scene.validate`):
    one that fails (grips slipping more than 0.1 mm, a limit, a collision) is PHYSICS_CHECK_FAILED,
    its message saying what failed."""
    core = getattr(scene, "core", scene)
    theta = np.asarray(core.theta if theta_start is None else theta_start, dtype=np.float64)
    if theta.shape != core.theta.shape or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta_start must be {core.theta.size} finite joint angles (rad)")
    r = _ctl.minimize(core, objective, theta, make_options(method, **options))
    # a converged result is one the physics check accepts too
    if r.status == OptimizerStatus.CONVERGED and hasattr(scene, "validate"):
        failures = scene.validate().failures
        if failures:
            r.fail_physics_check("converged, but the state fails the physics check: " + "; ".join(failures))
    return r


@dataclasses.dataclass
class CoarseToFineResult:
    """What :func:`minimize_coarse_to_fine` did: the coarse optimization, the fine one (started
    from the coarse joints), and the whole run's wall and CPU time (s)."""

    coarse: OptimizationResult
    fine: OptimizationResult
    wall_time: float
    cpu_time: float
    fine_start: str  #: how the fine mesh's first equilibrium was found: "interpolated" or "continuation"

    @property
    def status(self) -> OptimizerStatus:
        return self.fine.status

    @property
    def theta(self) -> np.ndarray:
        return self.fine.theta

    @property
    def mean_error(self) -> float:
        return self.fine.mean_error


def minimize_coarse_to_fine(fine, coarse, objective_for, theta_start=None, method: str = "gauss_newton",
                            coarse_method: str | None = None, fine_relative_tolerance: float = 1e-3,
                            **options) -> CoarseToFineResult:
    """Optimize on a coarse mesh of the object first, then finish on the fine mesh from the coarse
    joint angles: on a fine mesh every outer iteration costs seconds (a 93k-tet bar: about 2 s a
    factorization), and most of them are spent far from the answer, where the coarse mesh is as
    good a guide.

    ``fine`` and ``coarse`` are :class:`pliant.scenes.Scene` s of the same object, robot and grips
    (e.g. ``yumi_bar(mesh=make_bar(12))`` and ``yumi_bar()``); ``objective_for(scene)`` builds the
    objective on either (a centre-line target is the same curve on both; node targets must name
    each mesh's own nodes). The fine mesh's first equilibrium, at the coarse answer, is solved
    from the coarse equilibrium interpolated onto it (one Newton solve) and, if that fails, by
    continuation from the fine mesh's current state. The fine run stops once an iteration lowers
    the objective by less than ``fine_relative_tolerance`` (0.1 %): from the coarse answer it gets
    within that in a few iterations, and the rest of a full run creeps along a flat valley at
    seconds an iteration (on the 11664-tet bar: 3 iterations reach 0.3 % above the error that 20
    more reach). ``options`` set OptimizerOptions fields of both runs (a relative_tolerance there
    overrides fine_relative_tolerance). Use it when one fine iteration costs much more than the
    whole coarse run."""
    from .mesh import interpolate_on_mesh

    wall0, cpu0 = time.perf_counter(), time.process_time()
    coarse_result = minimize(coarse, objective_for(coarse), theta_start, coarse_method or method, **options)
    if coarse_result.status not in (OptimizerStatus.CONVERGED, OptimizerStatus.MAX_ITERATIONS,
                                    OptimizerStatus.LINE_SEARCH_FAILED, OptimizerStatus.TIME_LIMIT):
        raise RuntimeError(f"the coarse optimization failed: {coarse_result.brief_report()}")
    theta = np.asarray(coarse_result.theta, dtype=np.float64)
    guess = interpolate_on_mesh(coarse.mesh, coarse.positions, fine.mesh.rest_positions)
    start = "interpolated"
    summary = fine.core.solve_from_guess(theta, guess)
    if not summary.converged:
        start = "continuation"
        if not fine.core.solved:
            fine.solve()
        summary = fine.core.solve(theta)
        if not summary.converged:
            raise RuntimeError(f"statics on the fine mesh failed at the coarse answer: {summary.brief_report()}")
    fine_options = {"relative_tolerance": fine_relative_tolerance, **options}
    fine_result = minimize(fine, objective_for(fine), theta, method, **fine_options)
    return CoarseToFineResult(coarse_result, fine_result, time.perf_counter() - wall0, time.process_time() - cpu0, start)


PathLimits = _ctl.PathLimits
JointPath = _ctl.JointPath
ControlStatus = _ctl.ControlStatus
ActiveConstraint = _ctl.ActiveConstraint
#: the fraction of the hardware joint-velocity limits, and the seconds to reach it, that both the
#: controller's published path and the EGM streamer use by default
DEFAULT_VELOCITY_SCALE = _ctl.DEFAULT_VELOCITY_SCALE
DEFAULT_RAMP_TIME = _ctl.DEFAULT_RAMP_TIME


def time_to_1_percent(result: OptimizationResult) -> float:
    """Seconds until the mean error first came within 1% of its final value."""
    final = result.history[-1].error
    for h in result.history:
        if h.error <= final * 1.01 + 1e-12:
            return h.time
    return result.history[-1].time


def softest_frequency(margin: float) -> float:
    """The frequency (Hz) of the softest mode for a stability margin (1/s^2): sqrt(margin) / 2 pi,
    0 at (or past) buckling."""
    return float(np.sqrt(max(float(margin), 0.0)) / (2.0 * np.pi))


#: how far (rad) a robot may be from the scene's joints when streaming starts
START_TOLERANCE = float(np.radians(1.0))


def _point3(value, what: str) -> np.ndarray:
    p = np.asarray(value, dtype=np.float64)
    if p.size != 3:
        raise ValueError(f"{what} must be 3 numbers [x, y, z] (m), got {np.asarray(value).tolist()!r}")
    return p.reshape(3).copy()


def start_mismatch(measured, published, joint_names, tolerance: float = START_TOLERANCE) -> str | None:
    """Why streaming must not start, or None: the robot's measured joints (rad) must be where
    the simulation is (``published``), with the object in its grippers, or the real object would
    be moved along another path than the simulated one."""
    m = np.asarray(measured, dtype=np.float64).reshape(-1)
    p = np.asarray(published, dtype=np.float64).reshape(-1)
    if m.shape != p.shape or not np.all(np.isfinite(m)):
        return "no valid joint feedback from the robot yet"
    k = int(np.argmax(np.abs(m - p)))
    if abs(m[k] - p[k]) <= tolerance:
        return None
    return (f"the robot is not where the simulation is: joint {joint_names[k]} is at {np.degrees(m[k]):.1f} deg, "
            f"the scene at {np.degrees(p[k]):.1f} deg (tolerance {np.degrees(tolerance):.1f} deg); bring the robot "
            "to the scene's configuration, with the object in its grippers, before streaming")


def path_limits(robot, velocity_scale: float = DEFAULT_VELOCITY_SCALE, ramp_time: float = DEFAULT_RAMP_TIME) -> PathLimits:
    """Per-joint velocity and acceleration limits for a robot (a :class:`pliant.robots.Robot` or
    its model): ``velocity_scale`` times its hardware velocity limits, reached in ``ramp_time`` s."""
    return PathLimits.from_robot(getattr(robot, "model", robot), velocity_scale, ramp_time)


class ControllerFailed(RuntimeError):
    """The controller's thread stopped on an error; the message carries the thread's error."""


class Controller:
    """Interactive shape control: optimizer iterations run continuously in a background C++
    thread (the GIL released) while targets are added, moved or cleared from Python, from any
    thread, at any moment::

        ctl = pliant.control.Controller(scene)          # node targets + barriers
        with ctl:                                       # start() ... stop()
            ctl.set_target(node, [0.45, 0.05, 0.40])
            if ctl.wait_settled(5.0):                   # False on timeout; raises if the thread failed
                print(ctl.state.status_text, ctl.state.error)
            theta = ctl.state.theta                     # e.g. streamer.set_target(theta)

    What it publishes (``state``) is a joint path a real robot can follow: ``theta`` moves toward
    the optimizer's point (``state.goal``) within per-joint velocity and acceleration limits
    (``path_limits``; default: 30 % of the hardware velocity limits reached in 0.5 s, the EGM
    streamer's defaults), and ``x`` is the object's equilibrium solved along that path by
    continuation, so it is the branch the real object, moved along the same path, is on. Each
    optimizer step stays within ``lead_time`` seconds of full-speed motion of the path.

    ``state.status`` says what is going on, in the words the GUI, sequences and the CLI share:
    ``idle`` (no targets), ``working``, ``converged`` (mean error within ``target_tolerance``, the
    robot there), ``best reachable`` (nothing left to improve; ``state.active_constraint`` and
    ``state.status_text`` say what holds it: a joint limit, a collision, reach, or another
    equilibrium branch: the optimizer kept finding its answer on a branch the object, moved along
    the path, does not reach, e.g. a bar bowed down where the answer bows it up), ``failed``.
    ``state.stability_margin`` is the softest-mode eigenvalue of the object (1/s^2; zero at
    buckling) and ``state.snap_throughs`` counts jumps of the equilibrium along the path.

    ``stability_threshold`` (1/s^2) adds a barrier that keeps the stability margin above it
    (the status then says ``best reachable (stability)`` when that is what holds a target).
    ``regularization`` (m^2/rad^2) keeps joints the targets do not constrain where they were when
    the targets last changed; 0 turns it off. ``centerline=True`` adds a centre-line term (bars);
    ``terms`` adds further objective terms. ``clock_rate`` > 1 runs the path's clock faster than
    the wall clock (scripted sequences run faster than real time; never for a real robot). A step
    still running ``interrupt_after`` seconds after the targets changed is given up and the
    optimizer restarts on the new targets; stop() interrupts at once and leaves the scene at the
    published state. The optimizer stops (``best reachable``) once ``stall_window`` seconds of its
    steps, not held back by the path, lowered the objective by under 0.2 % and the error by under
    0.05 mm: along a barrier it could otherwise creep by micrometres for a minute (0 disables). The scene must not be solved by anyone else while the controller runs.
    """

    def __init__(self, scene, method: str = "gauss_newton", centerline: bool = False, terms=(),
                 joint_limits: bool = True, collisions: bool = True, clearance: bool = True,
                 regularization: float = 1e-6,
                 path_limits: PathLimits | None = None, lead_time: float = 0.25, clock_rate: float = 1.0,
                 target_tolerance: float = 5e-4, snap_tolerance: float = 2e-3, stability_period: float = 0.05,
                 stability_threshold: float | None = None, idle_wait: float = 0.02, interrupt_after: float = 0.25,
                 stall_window: float = 1.0, **optimizer_options) -> None:
        self.scene = scene
        self.method = method
        # the thread evaluates its terms while it runs: it gets its own copies of the C++ terms
        # (they keep workspaces), so the caller's stay safe to use; Python terms are shared
        extra = [t if isinstance(t, UserTerm) else copy.copy(t) for t in terms]
        if stability_threshold is not None:
            extra.append(scene.stability_barrier(stability_threshold))
        if joint_limits:
            extra.append(scene.joint_limit_barrier())
        if collisions and scene.robot.collision is not None:
            extra.append(scene.collision_barrier())
        if clearance and scene.robot.collision is not None:
            extra.append(scene.clearance_barrier())
        live_centerline = scene.centerline_target() if centerline else None
        #: the centre-line term's geometry (centers(x), rest_centers) and the last curve set, in a
        #: copy of the controller's own term (which its thread writes)
        self.centerline = copy.copy(live_centerline) if centerline else None
        opts = _ctl.ControllerOptions()
        opts.optimizer = make_options(method, **optimizer_options)
        if path_limits is not None:
            opts.path_limits = path_limits
        # each value is validated by the C++ controller, which names the bad one
        opts.regularization = float(regularization)
        opts.lead_time = float(lead_time)
        opts.clock_rate = float(clock_rate)
        opts.target_tolerance = float(target_tolerance)
        opts.snap_tolerance = float(snap_tolerance)
        opts.stability_period = float(stability_period)
        opts.idle_wait = float(idle_wait)
        opts.interrupt_after = float(interrupt_after)
        opts.stall_window = float(stall_window)
        self._core = _ctl.InteractiveController(scene.core, extra, live_centerline, opts)
        if any(isinstance(t, UserTerm) for t in extra):
            _holders_of_python_terms.add(self)
        self._targets: dict[int, np.ndarray] = {}
        # targets may change from any thread: the mirror and the core change together
        self._targets_lock = threading.Lock()

    def start(self) -> "Controller":
        self._core.start()
        return self

    def stop(self) -> None:
        """Stop the thread; :class:`ControllerFailed` if it had stopped on an error."""
        self._core.stop()
        self._raise_if_failed()

    def _raise_if_failed(self) -> None:
        err = self._core.last_error()
        if err:
            raise ControllerFailed(f"the controller thread stopped: {err}")

    def __enter__(self) -> "Controller":
        return self.start()

    def __del__(self) -> None:
        core = getattr(self, "_core", None)
        if core is not None and core.running:
            core.stop()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _release_python_terms(self) -> None:
        # at exit only: the C++ controller (which holds the terms) goes, the thread stopped first
        core, self._core = self._core, None
        if core.running:
            core.stop()

    @property
    def running(self) -> bool:
        return self._core.running

    @property
    def error(self) -> str | None:
        """Why the controller thread stopped, if it failed (None otherwise)."""
        return self._core.last_error() or None

    @property
    def path_limits(self) -> PathLimits:
        """The velocity (rad/s) and acceleration (rad/s^2) limits of the published path."""
        return self._core.path_limits

    def set_target(self, node: int, target) -> None:
        """Add or move the target of one node (m)."""
        t = _point3(target, f"set_target: the target of node {node}")
        with self._targets_lock:
            self._core.set_target(int(node), t)
            self._targets[int(node)] = t

    def set_targets(self, nodes, targets) -> None:
        """Replace all node targets: nodes (k,), targets (k, 3) m."""
        n = np.asarray(nodes, dtype=np.int64).reshape(-1)
        t = np.asarray(targets, dtype=np.float64)
        if t.size != 3 * n.size:
            raise ValueError(f"set_targets: {n.size} nodes need ({n.size}, 3) targets (m), got shape {t.shape}")
        t = np.ascontiguousarray(t.reshape(-1, 3))
        with self._targets_lock:
            self._core.set_targets(n, t)
            self._targets = {int(i): p.copy() for i, p in zip(n, t)}

    def remove_target(self, node: int) -> bool:
        with self._targets_lock:
            self._targets.pop(int(node), None)
            return self._core.remove_target(int(node))

    def clear_targets(self) -> None:
        with self._targets_lock:
            self._core.clear_targets()
            self._targets.clear()

    @property
    def targets(self) -> dict[int, np.ndarray]:
        """The node targets set through this controller: {node: (3,) target in m}."""
        with self._targets_lock:
            return {k: v.copy() for k, v in self._targets.items()}

    def set_centerline(self, curve) -> None:
        """Set the centre-line curve ((p, 3) points, m); an empty array clears it."""
        curve = np.ascontiguousarray(curve, dtype=np.float64).reshape(-1, 3)
        self._core.set_centerline(curve)
        if len(curve):
            self.centerline.set_curve(curve)
        else:
            self.centerline.clear()

    def restore(self, theta, x, targets: dict | None = None, centerline=None, settled: bool = False,
                branch_blocked: bool = False) -> None:
        """Go back to a state seen before (undo): the node targets ({node: (3,) m}) and the
        centre-line ((p, 3) m, or None) it had, and the optimizer restarted from (theta, x), the
        equilibrium seen then. The published path moves there within its limits. ``settled``:
        the controller had settled in that state; it then settles there again without optimizing,
        so the object is as it was seen. ``branch_blocked``: that settled state was blocked on the
        path's branch (``state.branch_blocked``), and its status says so again."""
        targets = {} if targets is None else targets
        nodes = np.fromiter((int(k) for k in targets), dtype=np.int64, count=len(targets))
        pts = np.array([np.asarray(targets[int(k)], dtype=np.float64).reshape(3) for k in nodes]).reshape(-1, 3)
        curve = np.zeros((0, 3)) if centerline is None else np.ascontiguousarray(centerline, dtype=np.float64).reshape(-1, 3)
        with self._targets_lock:
            self._core.restore(np.asarray(theta, dtype=np.float64).reshape(-1),
                               np.ascontiguousarray(x, dtype=np.float64).reshape(-1), nodes, pts, curve, bool(settled),
                               bool(branch_blocked))
            self._targets = {int(k): p.copy() for k, p in zip(nodes, pts)}

    def set_parameters(self, parameters: SceneParameters, observed=None) -> None:
        """New model parameters (material, grip stiffness, grip offsets; e.g. fitted to the real
        object by :class:`pliant.calibrate.ClosedLoop`), applied between iterations: the object
        is re-solved at the published joints under them, from the equilibrium it is on there, and
        the optimizer restarts from that state on the same targets. ``state.parameters_version``
        counts the updates applied (it reaches :attr:`parameters_staged`); an update the object
        has no equilibrium under is refused, ``state.parameters_error`` saying why, and the
        previous parameters kept. ``observed=(theta, x)``: the equilibrium (x, (n, 3) or flat, m)
        the real object was seen in at joints theta; the object is then re-solved from it, so the
        model goes onto the branch the real object is on (if Newton does not converge from
        there, it stays where the parameters alone put it). The robot does not move for it.
        ValueError for invalid parameters or an observed state of the wrong size or not finite."""
        if observed is None:
            self._core.set_parameters(parameters)
            return
        theta, x = observed
        self._core.set_parameters(parameters, np.asarray(theta, dtype=np.float64).reshape(-1),
                                  np.asarray(x, dtype=np.float64).reshape(-1))

    @property
    def parameters_staged(self) -> int:
        """Parameter updates handed to the controller so far."""
        return self._core.parameters_staged

    def published_twin(self, timeout: float = 30.0):
        """An independent scene (``pliant._core`` ShapeScene) at the published state: joints, the
        equilibrium there and the parameters in use. Made by the controller's thread between
        iterations, so it is safe while the controller runs (work beside it, e.g. a fit)."""
        return self._core.published_twin(float(timeout))

    @property
    def state(self):
        """The latest published ControllerState (theta, goal, x, error, status, ...); ``error``
        (mean target distance, m) is NaN while no target is set."""
        return self._core.state()

    def history(self) -> np.ndarray:
        """(k, 3) array of (time s, mean error m, objective) of the published samples."""
        h = self._core.history()
        return np.array([(e.time, e.error, e.objective) for e in h]).reshape(-1, 3)

    @property
    def settled(self) -> bool:
        """Settled on the latest targets: converged, best reachable or idle, the robot at rest."""
        return self._core.settled

    def wait_settled(self, timeout: float) -> bool:
        """Block until the controller settled on the current targets (converged, best reachable
        or idle, with the robot at rest there): True; False on timeout, or at once when it was
        not started or was stopped. :class:`ControllerFailed`, with the thread's error, as soon
        as the thread stops on an error (e.g. a Python term that raised): a dead thread never
        looks like a slow one."""
        if self._core.wait_settled(float(timeout)):
            return True
        self._raise_if_failed()
        return False
