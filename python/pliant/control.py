"""Shape control: objectives over the equilibrium x(theta) and optimizers over the joint angles.

A :class:`~pliant.scenes.Scene` gives x(theta) and its sensitivity; objective terms measure how
far the object is from what the user wants (node targets, a centre-line) plus soft barriers for
joint limits and self-collision; :func:`minimize` finds the joint angles. Units: m, rad, s.
"""

from __future__ import annotations

import numpy as np

from ._core import control as _ctl

ShapeScene = _ctl.ShapeScene
ObjectiveTerm = _ctl.ObjectiveTerm
NodeTargets = _ctl.NodeTargets
CenterlineTarget = _ctl.CenterlineTarget
JointLimitBarrier = _ctl.JointLimitBarrier
CollisionBarrier = _ctl.CollisionBarrier
Smoothness = _ctl.Smoothness
UserTerm = _ctl.UserTerm
Objective = _ctl.Objective
Barrier = _ctl.Barrier
OptimizerOptions = _ctl.OptimizerOptions
OptimizerMethod = _ctl.OptimizerMethod
OptimizerStatus = _ctl.OptimizerStatus
OptimizationResult = _ctl.OptimizationResult

METHODS = ("lbfgs", "bfgs", "gauss_newton", "ipopt")

__all__ = [
    "ShapeScene", "ObjectiveTerm", "NodeTargets", "CenterlineTarget", "JointLimitBarrier", "CollisionBarrier",
    "Smoothness", "UserTerm", "Objective", "Barrier", "OptimizerOptions", "OptimizerMethod", "OptimizerStatus",
    "OptimizationResult", "minimize", "make_options", "METHODS", "Controller",
]


def make_options(method: str = "lbfgs", **options) -> OptimizerOptions:
    """OptimizerOptions for ``method`` (one of METHODS) with any field set by keyword, e.g.
    ``make_options("bfgs", max_iterations=50, error_tolerance=1e-4)``."""
    o = OptimizerOptions()
    o.method = _ctl.optimizer_method_from_string(method)
    for key, value in options.items():
        if not hasattr(o, key):
            raise ValueError(f"unknown optimizer option {key!r}; options: {', '.join(n for n in dir(o) if not n.startswith('_'))}")
        setattr(o, key, value)
    return o


def minimize(scene, objective: Objective, theta_start=None, method: str = "gauss_newton", **options) -> OptimizationResult:
    """Minimise ``objective`` over the joint angles from ``theta_start`` (default: the scene's
    current configuration). ``scene`` is a :class:`pliant.scenes.Scene` or a ShapeScene.

    ``method``: "gauss_newton" (Levenberg-Marquardt on the sensitivity Jacobian, the default and
    the fastest here), "lbfgs" / "bfgs" (the paper's quasi-Newton; they can stall where the
    object is close to buckling, since x(theta) is then nearly singular), or "ipopt" (joint
    limits and collisions as hard constraints). ``options`` set OptimizerOptions fields."""
    core = getattr(scene, "core", scene)
    theta = np.asarray(core.theta if theta_start is None else theta_start, dtype=np.float64)
    if theta.shape != core.theta.shape or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta_start must be {core.theta.size} finite joint angles (rad)")
    return _ctl.minimize(core, objective, theta, make_options(method, **options))


class Controller:
    """Interactive shape control: optimizer iterations run continuously in a background C++
    thread (the GIL released) while targets are added, moved or cleared from Python, from any
    thread, at any moment. The latest state (theta within the joint limits, x, error) and the
    history are readable at any time::

        ctl = pliant.control.Controller(scene)          # node targets + barriers
        with ctl:                                       # start() ... stop()
            ctl.set_target(node, [0.45, 0.05, 0.40])
            ctl.wait_converged(2.0)
            theta = ctl.state.theta                     # e.g. streamer.set_target(theta)

    ``centerline=True`` adds a centre-line term (bars); ``terms`` adds further objective terms.
    A step still running ``interrupt_after`` seconds after the targets changed is given up and
    the optimizer restarts on the new targets (``state.interrupted_steps`` counts them); stop()
    interrupts at once. The scene must not be solved by anyone else while the controller runs.
    """

    def __init__(self, scene, method: str = "gauss_newton", centerline: bool = False, terms=(),
                 joint_limits: bool = True, collisions: bool = True, smoothness_weight: float = 0.0,
                 idle_wait: float = 0.02, interrupt_after: float = 0.25, **optimizer_options) -> None:
        self.scene = scene
        self.method = method
        extra = list(terms)
        if joint_limits:
            extra.append(scene.joint_limit_barrier())
        if collisions and scene.robot.collision is not None:
            extra.append(scene.collision_barrier())
        self.centerline = scene.centerline_target() if centerline else None
        opts = _ctl.ControllerOptions()
        opts.optimizer = make_options(method, **optimizer_options)
        opts.smoothness_weight = float(smoothness_weight)
        opts.idle_wait = float(idle_wait)
        opts.interrupt_after = float(interrupt_after)  # validated by the C++ controller
        self._core = _ctl.InteractiveController(scene.core, extra, self.centerline, opts)
        self._targets: dict[int, np.ndarray] = {}

    def start(self) -> "Controller":
        self._core.start()
        return self

    def stop(self) -> None:
        self._core.stop()
        err = self._core.last_error()
        if err:
            raise RuntimeError(f"the controller thread stopped: {err}")

    def __enter__(self) -> "Controller":
        return self.start()

    def __del__(self) -> None:
        core = getattr(self, "_core", None)
        if core is not None and core.running:
            core.stop()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._core.running

    @property
    def error(self) -> str | None:
        """Why the controller thread stopped, if it failed (None otherwise)."""
        return self._core.last_error() or None

    def set_target(self, node: int, target) -> None:
        """Add or move the target of one node (m)."""
        t = np.asarray(target, dtype=np.float64).reshape(3)
        self._core.set_target(int(node), t)
        self._targets[int(node)] = t.copy()

    def set_targets(self, nodes, targets) -> None:
        """Replace all node targets: nodes (k,), targets (k, 3) m."""
        n = np.asarray(nodes, dtype=np.int64).reshape(-1)
        t = np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 3)
        self._core.set_targets(n, t)
        self._targets = {int(i): p.copy() for i, p in zip(n, t)}

    def remove_target(self, node: int) -> bool:
        self._targets.pop(int(node), None)
        return self._core.remove_target(int(node))

    def clear_targets(self) -> None:
        self._core.clear_targets()
        self._targets.clear()

    @property
    def targets(self) -> dict[int, np.ndarray]:
        """The node targets set through this controller: {node: (3,) target in m}."""
        return {k: v.copy() for k, v in self._targets.items()}

    def set_centerline(self, curve) -> None:
        """Set the centre-line curve ((p, 3) points, m); an empty array clears it."""
        self._core.set_centerline(np.ascontiguousarray(curve, dtype=np.float64).reshape(-1, 3))

    @property
    def state(self):
        """The latest published ControllerState (theta, x, error, iterations, converged, ...);
        ``error`` (mean target distance, m) is NaN while no target is set."""
        return self._core.state()

    def history(self) -> np.ndarray:
        """(k, 3) array of (time s, mean error m, objective) per iteration since start()."""
        h = self._core.history()
        return np.array([(e.time, e.error, e.objective) for e in h]).reshape(-1, 3)

    def wait_converged(self, timeout: float) -> bool:
        """Block until the current targets are converged (True) or timeout seconds passed."""
        return self._core.wait_converged(float(timeout))
