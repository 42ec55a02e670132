"""What the user is editing in the GUI, independent of how it is drawn: node targets, the
centre-line control points, undo and redo, the optimizer choice and the error trace, on top of an
interactive :class:`~pliant.control.Controller` that keeps optimizing in its own C++ thread.

Every method returns at once: edits are staged into the controller (which picks them up between
iterations) and switching the optimizer happens in a helper thread, so a browser callback never
waits on a statics solve.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .. import control
from .geometry import Surface, catmull_rom, curve_length, drag_control_point

MODES = ("nodes", "centerline")
#: the optimizers that run step by step in the interactive controller (Ipopt runs whole solves:
#: pliant.control.minimize(..., method="ipopt"))
INTERACTIVE_METHODS = ("gauss_newton", "lbfgs", "bfgs")


def _check_method(method: str) -> None:
    if method not in INTERACTIVE_METHODS:
        raise ValueError(f"unknown optimizer {method!r}; choose one of {', '.join(INTERACTIVE_METHODS)}")


def _checked_threshold(threshold) -> float | None:
    """None (no stability barrier) or a positive finite margin in 1/s^2."""
    if threshold is None:
        return None
    try:
        value = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"the stability threshold must be a number (1/s^2) or None, got {threshold!r}") from None
    if not (value > 0 and np.isfinite(value)):
        raise ValueError(f"the stability threshold must be a positive finite margin (1/s^2) or None (off), got {value}")
    return value


@dataclass
class Edit:
    """One undoable state: what the user asked for, and the state (theta, x) the robot and the
    object were in. x(theta) can have several equilibria, so undo needs x, not only theta."""

    mode: str
    targets: dict[int, np.ndarray]
    control_points: np.ndarray | None
    theta: np.ndarray
    x: np.ndarray
    settled: bool = False  #: the controller had settled there: undo shows it as it was
    parameters_version: int = 0  #: the model it was settled under (parameter updates applied)
    branch_blocked: bool = False  #: settled there blocked on the path's branch (its status said so)


@dataclass
class Trace:
    """The mean target error over wall time since the session started, and when targets changed."""

    times: list[float] = field(default_factory=list)
    errors_mm: list[float] = field(default_factory=list)
    changes: list[float] = field(default_factory=list)
    limit: int = 4000
    count: int = 0  #: samples ever added (the lists keep the last ``limit``)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, t: float, error_m: float) -> None:
        if np.isfinite(error_m):
            with self._lock:
                self.times.append(t)
                self.errors_mm.append(error_m * 1e3)
                self.count += 1
                if len(self.times) > self.limit:
                    del self.times[0], self.errors_mm[0]

    def mark_change(self, t: float) -> None:
        with self._lock:
            self.changes.append(t)
            if len(self.changes) > 4 * self.limit:  # a long session of drags: keep the recent ones
                del self.changes[: len(self.changes) // 2]

    def snapshot(self) -> tuple[list[float], list[float], list[float], int]:
        """Consistent copies (times, errors_mm, changes, count), safe against a concurrent add."""
        with self._lock:
            return list(self.times), list(self.errors_mm), list(self.changes), self.count


class ShapingSession:
    """Targets for one scene and the controller that chases them.

    ``method`` is one of :data:`INTERACTIVE_METHODS`. ``stability_threshold`` (1/s^2, default
    None: off) keeps the object's stability margin above it (see :class:`pliant.control.Controller`).
    ``num_control_points`` control points describe the centre-line curve (bars only); they start
    on the bar's current centre-line.
    """

    def __init__(self, scene, method: str = "gauss_newton", num_control_points: int = 7,
                 undo_limit: int = 100, stability_threshold: float | None = None) -> None:
        _check_method(method)
        self._stability_threshold = _checked_threshold(stability_threshold)
        self.scene = scene
        self.surface = Surface(scene.mesh)
        self.gripped = np.unique(np.asarray(scene.core.grip_nodes, dtype=np.int64))
        self.has_centerline = scene.axis is not None
        self._lock = threading.RLock()
        self._method = method
        self._mode = "nodes"
        self._targets: dict[int, np.ndarray] = {}
        self._undo: list[Edit] = []
        self._redo: list[Edit] = []
        self._undo_limit = int(undo_limit)
        self._drag_base: np.ndarray | None = None  # control points when the current drag began
        self._control_points: np.ndarray | None = None
        self._num_control_points = max(2, int(num_control_points))
        self._switching: threading.Thread | None = None
        self._parameters = None  # the last model parameters set (kept across controllers)
        self._error: str | None = None
        self._dead: str | None = None
        self.trace = Trace()
        self._t0 = time.monotonic()
        self._ctl = self._make_controller(method, self._stability_threshold)
        self._ctl.start()
        self._last_state = self._ctl.state

    # --- controller ---------------------------------------------------------------------------
    def _make_controller(self, method: str, stability_threshold: float | None) -> control.Controller:
        return control.Controller(self.scene, method=method, centerline=self.has_centerline,
                                  stability_threshold=stability_threshold)

    def _push_to(self, ctl: control.Controller) -> None:
        """Give a controller everything the user asked for (called with the lock held)."""
        if self._parameters is not None:  # already in the scene, unless the old one stopped first
            ctl.set_parameters(self._parameters)
        nodes = np.fromiter(self._targets.keys(), dtype=np.int64, count=len(self._targets))
        pts = np.array([self._targets[int(n)] for n in nodes]).reshape(-1, 3)
        ctl.set_targets(nodes, pts)
        if self.has_centerline:
            ctl.set_centerline(self._active_curve())

    def _active_curve(self) -> np.ndarray:
        return self.curve() if self._mode == "centerline" else np.zeros((0, 3))

    @property
    def path_limits(self) -> control.PathLimits:
        """The velocity and acceleration limits of the published joint path."""
        return self._ctl.path_limits

    @property
    def method(self) -> str:
        return self._method

    @property
    def switching(self) -> bool:
        t = self._switching
        return t is not None and t.is_alive()

    @property
    def stability_threshold(self) -> float | None:
        """The stability margin (1/s^2) the controller keeps the object above, or None (off)."""
        return self._stability_threshold

    def set_method(self, method: str) -> None:
        """Switch the optimizer (one of INTERACTIVE_METHODS). A helper thread stops the old
        controller (a running step is interrupted) and starts the new one from the joint angles
        reached, with the same targets; switches queue up in the order asked."""
        _check_method(method)
        with self._lock:
            if method != self._method:
                self._method = method
                self._reconfigure(f"switching to {method}")

    def set_stability_threshold(self, threshold: float | None) -> None:
        """Keep the stability margin above ``threshold`` (1/s^2), or None: no such barrier. The
        controller is rebuilt as for an optimizer switch, from the state reached and with the same
        targets."""
        threshold = _checked_threshold(threshold)
        with self._lock:
            if threshold != self._stability_threshold:
                self._stability_threshold = threshold
                self._reconfigure("setting the stability threshold" if threshold is not None
                                  else "turning the stability barrier off")

    def _reconfigure(self, what: str) -> None:
        """Replace the controller by one of the current settings, in a helper thread (called with
        the lock held); reconfigurations queue up in the order asked."""
        previous = self._switching
        self._switching = threading.Thread(target=self._switch, args=(self._method, self._stability_threshold,
                                                                      what, previous),
                                           daemon=True, name="pliant-gui-switch")
        self._switching.start()

    def _switch(self, method: str, threshold: float | None, what: str, previous: threading.Thread | None) -> None:
        if previous is not None:
            previous.join()
        try:
            # made before stopping the old one, so a bad choice changes nothing: a controller reads
            # no scene state until start(), which comes once the old one has stopped
            new = self._make_controller(method, threshold)
        except Exception as err:
            self._error = f"{what} failed: {err}"
            return
        old = self._ctl
        try:
            old.stop()
        except RuntimeError as err:  # the old thread had failed: say so, and go on with the new one
            self._error = str(err)
        with self._lock:
            self._push_to(new)
            new.start()
            self._ctl = new
        self._error = None

    def close(self) -> None:
        """Stop the controller; RuntimeError if its thread had failed (it is stopped anyway)."""
        t = self._switching
        if t is not None:
            t.join()
        self._ctl.stop()

    def set_parameters(self, parameters, observed=None) -> None:
        """New model parameters (e.g. fitted by :class:`pliant.calibrate.ClosedLoop`): the
        controller re-solves the object where the robot is, from ``observed=(theta, x)`` if
        given, and re-targets (see :meth:`pliant.control.Controller.set_parameters`); kept when
        the optimizer is switched."""
        with self._lock:
            self._ctl.set_parameters(parameters, observed=observed)
            self._parameters = parameters

    @property
    def parameters(self):
        """The model parameters last set with :meth:`set_parameters` (None: the scene's own)."""
        return self._parameters

    def published_twin(self, timeout: float = 30.0):
        """An independent scene at the published state (see :meth:`pliant.control.Controller.published_twin`)."""
        return self._ctl.published_twin(timeout)

    # --- reading ------------------------------------------------------------------------------
    def state(self):
        """The latest ControllerState (theta, x, error, iterations, converged, ...). A controller
        thread that died is reported in :attr:`error_message`."""
        ctl = self._ctl
        self._last_state = ctl.state
        # dead only if it is still the current one once no switch is under way (a switch
        # stops the old controller before it publishes the new one)
        dead = not ctl.running and not self.switching and ctl is self._ctl
        self._dead = f"the optimizer stopped: {ctl.error or 'no reason given'}" if dead else None
        return self._last_state

    @property
    def settled(self) -> bool:
        """The controller has settled on the current targets: converged, best reachable or idle,
        with the robot at rest there."""
        self.state()  # notices a dead controller
        return self._ctl.settled

    @property
    def error_message(self) -> str | None:
        """Why the optimizer is not running (its thread failed) or the last switch failed."""
        return self._dead or self._error

    def sample(self, state=None) -> None:
        """Append the error of ``state`` (default: the latest) to the trace (the GUI calls this
        at its refresh rate with the state it draws)."""
        self.trace.add(time.monotonic() - self._t0, (self.state() if state is None else state).error)

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def targets(self) -> dict[int, np.ndarray]:
        with self._lock:
            return {k: v.copy() for k, v in self._targets.items()}

    @property
    def control_points(self) -> np.ndarray:
        """(k, 3) centre-line control points (m); they start on the bar's current centre-line."""
        with self._lock:
            if self._control_points is None:
                self._control_points = self._initial_control_points()
            return self._control_points.copy()

    def curve(self) -> np.ndarray:
        """The centre-line target curve: a Catmull-Rom spline through the control points."""
        return catmull_rom(self.control_points)

    def centerline_now(self, x=None) -> np.ndarray:
        """(stations, 3) centre-line of the object at positions x (default: the latest state)."""
        return np.asarray(self._ctl.centerline.centers(self.state().x if x is None else x), dtype=np.float64)

    def _initial_control_points(self) -> np.ndarray:
        centers = self.centerline_now()
        pick = np.linspace(0, len(centers) - 1, self._num_control_points).round().astype(int)
        return centers[pick].copy()

    @property
    def bar_length(self) -> float:
        """Length of the bar's centre-line at rest (m): the length a sketched curve keeps."""
        return curve_length(self._ctl.centerline.rest_centers)

    # --- editing ------------------------------------------------------------------------------
    def _snapshot(self) -> Edit:
        settled = self._ctl.settled  # before the state: a state read after it is the settled one
        st = self._ctl.state
        return Edit(self._mode, {k: v.copy() for k, v in self._targets.items()},
                    None if self._control_points is None else self._control_points.copy(),
                    np.array(st.theta, dtype=np.float64), np.array(st.x, dtype=np.float64), settled,
                    int(st.parameters_version), bool(st.branch_blocked))

    def _checkpoint(self) -> None:
        self._undo.append(self._snapshot())
        if len(self._undo) > self._undo_limit:
            del self._undo[0]
        self._redo.clear()
        self._drag_base = None

    def _changed(self) -> None:
        self.trace.mark_change(time.monotonic() - self._t0)

    @staticmethod
    def _point(p) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"a target must be a finite point (m), got {p.tolist()}")
        return p

    def pick(self, origin, direction):
        """The surface node a ray (from a click) hits first, with the hit point, or None."""
        return self.surface.pick(self.state().x, origin, direction)

    def node_position(self, node: int) -> np.ndarray:
        return np.asarray(self.state().x[int(node)], dtype=np.float64)

    def add_target(self, node: int, target=None) -> None:
        """Create a target for a node (default: where the node is now) as one undoable edit."""
        node = int(node)
        if not 0 <= node < self.scene.mesh.num_nodes:
            raise ValueError(f"node {node} outside [0, {self.scene.mesh.num_nodes})")
        p = self.node_position(node) if target is None else self._point(target)
        with self._lock:
            self._checkpoint()
            self._set_mode("nodes")
            self._targets[node] = p
            self._ctl.set_target(node, p)
            self._changed()

    def begin_edit(self) -> None:
        """Mark the start of a drag: undo returns to the state before it."""
        with self._lock:
            self._checkpoint()
            self._drag_base = self.control_points if self.has_centerline else None

    def move_target(self, node: int, target) -> None:
        """Move an existing target (while dragging: no undo step of its own)."""
        p = self._point(target)
        with self._lock:
            if int(node) not in self._targets:
                raise KeyError(f"node {node} has no target")
            self._targets[int(node)] = p
            self._ctl.set_target(int(node), p)
            self._changed()

    def remove_target(self, node: int) -> bool:
        with self._lock:
            if int(node) not in self._targets:
                return False
            self._checkpoint()
            del self._targets[int(node)]
            self._ctl.remove_target(int(node))
            self._changed()
            return True

    def move_control_point(self, index: int, point) -> None:
        """Drag one centre-line control point to ``point`` (switches to centre-line mode). The
        other points follow as a bendable rod of the bar's length would (see
        :func:`~pliant.gui.geometry.drag_control_point`), so the curve stays smooth and as long
        as the bar: a curve the bar held at its ends can take. Within a drag (after begin_edit)
        the result depends only on where the point is now, not on the way it went."""
        p = self._point(point)
        with self._lock:
            base = self._drag_base if self._drag_base is not None else self.control_points
            if not 0 <= int(index) < len(base):
                raise IndexError(f"control point {index} outside [0, {len(base)})")
            cps = drag_control_point(base, int(index), p, self.bar_length)
            self._control_points = cps
            self._set_mode("centerline")
            self._ctl.set_centerline(self.curve())
            self._changed()

    def set_mode(self, mode: str) -> None:
        """'nodes' (node targets) or 'centerline' (the curve; bars only), as one undoable edit.
        Entering a mode clears what the other one asked for."""
        with self._lock:
            if mode == self._mode:
                return
            self._checkpoint()
            self._set_mode(mode)
            self._changed()

    def _set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
        if mode == "centerline" and not self.has_centerline:
            raise ValueError(f"scene {self.scene.name!r} has no bar axis, so no centre-line mode")
        if mode == self._mode:
            return
        self._mode = mode
        if mode == "centerline":
            self._targets.clear()
            self._ctl.clear_targets()
            self._ctl.set_centerline(self.curve())
        else:
            self._ctl.set_centerline(np.zeros((0, 3)))

    def clear(self) -> None:
        """Remove every target and the curve (undoable); the controller then holds its pose."""
        with self._lock:
            self._checkpoint()
            self._targets.clear()
            self._ctl.clear_targets()
            if self.has_centerline:
                self._control_points = None  # back on the bar's centre-line next time
                self._ctl.set_centerline(np.zeros((0, 3)))
            self._mode = "nodes"
            self._changed()

    def undo(self) -> bool:
        """Return to the state before the last edit: its targets, and the robot and object as
        they were (the path moves back within its limits); False when there is nothing to undo."""
        return self._step_history(self._undo, self._redo)

    def redo(self) -> bool:
        """Re-apply the last undone edit, with the state it had reached; False when none."""
        return self._step_history(self._redo, self._undo)

    def _step_history(self, source: list, sink: list) -> bool:
        with self._lock:
            if not source:
                return False
            e = source.pop()
            sink.append(self._snapshot())
            self._mode, self._targets, self._control_points = e.mode, e.targets, e.control_points
            self._drag_base = None
            curve = self._active_curve() if self.has_centerline else None
            # settled under another model (a ClosedLoop update since): the optimizer confirms it
            settled = e.settled and e.parameters_version == self._ctl.state.parameters_version
            self._ctl.restore(e.theta, e.x, self._targets, curve if curve is not None and len(curve) else None,
                              settled=settled, branch_blocked=settled and e.branch_blocked)
            self._changed()
            return True

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)
