"""``pliant bench interactive``: a fixed script of edits on the default bar, played through the same
editing session the GUI uses (:class:`pliant.gui.ShapingSession`), as a user would make them.

Each edit is a node drag (begin_edit, then target moves at 30 Hz for 0.4 s, as the browser
sends them), a target out of reach, a centre-line control-point drag, undo, redo or clear. After
it the script waits until the controller has settled (converged, best reachable or idle, the
robot at rest). Per edit it reports:

- seconds from the end of the edit to settled, wall and CPU (the whole process: the controller's
  C++ thread included), and how long of that the robot was still moving (the published path is
  limited to the robot's speeds, so a long move cannot settle faster than the arm travels);
- the final mean target error, and that of an offline multi-start solve of the same targets
  (Levenberg-Marquardt from the interactive result, the reference configuration and three
  perturbed starts, the best kept) for comparison;
- the peak joint speed of the published path over its limit;
- the smallest stability margin (softest-mode eigenvalue, 1/s^2) while it settled;
- for undo and redo, the difference from the error of the state returned to, and the largest node
  distance from that state's shape (the object can meet the targets on another equilibrium).

Targets on a 2-core machine: every edit settles within 1 s; peak speed / limit <= 1; undo returns
to the earlier error within 0.1 mm; the interactive error within 10 % (or 0.5 mm) of the offline one.
"""

from __future__ import annotations

import time

import numpy as np

from . import control, scenes

SETTLE_TIMEOUT = 30.0  # s: an edit not settled by then is reported as such (and the next one waits for nothing)
DRAG_SECONDS, DRAG_RATE = 0.4, 30.0

COLUMNS = [
    ("edit", "edit", "{}"),
    ("settle_wall_s", "settle wall s", "{:.3f}"),
    ("settle_cpu_s", "settle CPU s", "{:.3f}"),
    ("motion_s", "robot moving s", "{:.3f}"),
    ("error_mm", "error mm", "{:.3f}"),
    ("offline_error_mm", "offline mm", "{:.3f}"),
    ("status", "status", "{}"),
    ("peak_speed_ratio", "speed/limit", "{:.3f}"),
    ("min_margin", "min margin 1/s^2", "{:.0f}"),
    ("returned_mm", "undo/redo diff mm", "{:.3f}"),
    ("returned_x_mm", "undo/redo shape diff mm", "{:.3f}"),
]


def _script(session) -> list[tuple[str, object]]:
    """(name, action) pairs; an action gets the session and plays one edit."""
    x = session.state().x
    top = session.surface.nodes[x[session.surface.nodes, 2] > x[:, 2].max() - 1e-6]
    along = (x[top] - x.mean(axis=0)) @ session.scene.axis
    mid = int(top[np.argmin(np.abs(along))])
    side = int(top[np.argmin(np.abs(along - 0.08))])

    def drag_through(move, start, offset):
        """Moves at the browser's rate, from start to start + offset, after begin_edit."""
        session.begin_edit()
        steps = int(DRAG_SECONDS * DRAG_RATE)
        for k in range(1, steps + 1):
            move(start + np.asarray(offset) * k / steps)
            time.sleep(1.0 / DRAG_RATE)

    def drag(node, offset):
        def act(s):
            start = s.targets.get(node, s.node_position(node))
            if node not in s.targets:
                s.add_target(node, start)
            drag_through(lambda p: s.move_target(node, p), start, offset)
        return act

    def drag_point(index, offset):
        return lambda s: drag_through(lambda p: s.move_control_point(index, p), s.control_points[index], offset)

    return [
        ("drag the middle up 3 cm", drag(mid, [0.0, 0.0, 0.03])),
        ("drag a second node 2 cm toward the robot", drag(side, [-0.02, 0.0, 0.0])),
        ("a target out of reach (80 cm out)", lambda s: s.add_target(mid, s.targets[mid] + [0.8, 0.0, 0.0])),
        ("undo", lambda s: s.undo()),
        ("redo", lambda s: s.redo()),
        ("undo again", lambda s: s.undo()),
        ("clear", lambda s: s.clear()),
        ("centre-line: drag point 3 up 4 cm", drag_point(3, [0.0, 0.0, 0.04])),
        ("centre-line: drag point 5 down 3 cm", drag_point(5, [0.0, 0.0, -0.03])),
        ("centre-line: undo", lambda s: s.undo()),
        ("centre-line: redo", lambda s: s.redo()),
        ("clear again", lambda s: s.clear()),
    ]


def _offline_error(scene, x0, session, theta_final, x_final, starts: int = 3, seed: int = 7) -> float:
    """The best mean target error of offline LM solves of the session's current targets."""
    if session.mode == "centerline":
        term = scene.centerline_target()
        term.set_curve(session.curve())
    elif session.targets:
        nodes = list(session.targets)
        term = scene.node_targets(nodes, [session.targets[n] for n in nodes])
    else:
        return float("nan")
    obj = scene.objective(term)
    rng = np.random.default_rng(seed)
    candidates = [(theta_final, x_final), (scene.theta0, x0)]
    lo, hi = scene.robot.lower_limits, scene.robot.upper_limits
    candidates += [(np.clip(scene.theta0 + rng.uniform(-0.15, 0.15, scene.robot.nq), lo, hi), None)
                   for _ in range(starts)]
    best = float("inf")
    for theta, x in candidates:
        scene.core.set_state(scene.theta0, x0)
        if x is not None:
            scene.core.set_state(theta, x)
        elif not scene.core.solve(theta).converged:
            continue
        r = control.minimize(scene, obj, method="gauss_newton", max_iterations=100)
        if np.isfinite(r.mean_error):
            best = min(best, r.mean_error)
    return best


def _settle(session, limits) -> dict:
    """Wait until settled; the wall and CPU seconds it took, peak speed ratio and smallest margin."""
    w0, c0 = time.perf_counter(), time.process_time()
    t_path0 = session.state().time
    prev, peak, margin = None, 0.0, float("inf")
    moving_until = t_path0
    settled_at = None
    while time.perf_counter() - w0 < SETTLE_TIMEOUT:
        st = session.state()
        if prev is not None and st.time > prev[0]:
            v = np.abs(st.theta - prev[1]) / (st.time - prev[0])
            peak = max(peak, float(np.max(v / limits.max_velocity)))
        if prev is None or st.time > prev[0]:
            prev = (st.time, st.theta.copy())
        if st.stability_margin > 0:
            margin = min(margin, st.stability_margin)
        if st.moving:
            moving_until = st.time
        if session.settled:
            settled_at = (time.perf_counter() - w0, time.process_time() - c0)
            break
        time.sleep(0.002)
    st = session.state()
    wall, cpu = settled_at if settled_at is not None else (float("nan"), float("nan"))
    return {"settle_wall_s": wall, "settle_cpu_s": cpu, "motion_s": moving_until - t_path0,
            "error_mm": st.error * 1e3, "status": st.status_text,
            "peak_speed_ratio": peak, "min_margin": margin, "theta": st.theta.copy(), "x": np.array(st.x)}


def run_once(offline: bool = True) -> list[dict]:
    from .gui.session import ShapingSession

    scene = scenes.yumi_bar()
    offline_scene = scenes.yumi_bar()
    offline_scene.core.solve_reference()
    x0 = offline_scene.positions.copy()
    session = ShapingSession(scene)
    limits = session.path_limits
    rows = []
    # the (error, shape) of the state each undo / redo should return to, mirroring the session's stacks
    undo_states, redo_states = [], []
    try:
        first = _settle(session, limits)
        last = (first["error_mm"], first["x"])
        for name, act in _script(session):
            act(session)
            row = _settle(session, limits)
            row["edit"] = name
            expected = None
            if name.endswith("undo") or name.startswith("undo"):
                expected = undo_states.pop()
                redo_states.append(last)
            elif name.endswith("redo"):
                expected = redo_states.pop()
                undo_states.append(last)
            else:
                undo_states.append(last)
                redo_states.clear()
            row["returned_mm"] = abs(row["error_mm"] - expected[0]) if expected else float("nan")
            row["returned_x_mm"] = (float(np.max(np.linalg.norm(row["x"] - expected[1], axis=1))) * 1e3
                                    if expected else float("nan"))
            if offline:
                row["offline_error_mm"] = _offline_error(offline_scene, x0, session, row["theta"], row["x"]) * 1e3
            else:
                row["offline_error_mm"] = float("nan")
            rows.append(row)
            last = (row["error_mm"], row["x"])
    finally:
        session.close()
    return rows


def _worst(col: list[dict], key: str) -> float:
    values = [c[key] for c in col]
    return float(np.nanmax(values)) if any(np.isfinite(v) for v in values) else float("nan")


def run(repeats: int = 3, offline: bool = True) -> list[dict]:
    """Play the script `repeats` times; per edit: medians of the times and errors, the largest
    speed ratio and undo difference, the smallest margin."""
    runs = [run_once(offline=offline and k == 0) for k in range(repeats)]
    out = []
    for i, first in enumerate(runs[0]):
        col = [r[i] for r in runs]
        med = lambda key: float(np.nanmedian([c[key] for c in col])) if any(np.isfinite(c[key]) for c in col) else float("nan")  # noqa: E731
        out.append({
            "edit": first["edit"],
            "settle_wall_s": med("settle_wall_s"), "settle_cpu_s": med("settle_cpu_s"), "motion_s": med("motion_s"),
            "error_mm": med("error_mm"), "offline_error_mm": first.get("offline_error_mm", float("nan")),
            "status": first["status"],
            "peak_speed_ratio": max(c["peak_speed_ratio"] for c in col),
            "min_margin": min(c["min_margin"] for c in col),
            "returned_mm": _worst(col, "returned_mm"),
            "returned_x_mm": _worst(col, "returned_x_mm"),
        })
    return out


def verdicts(rows: list[dict]) -> list[str]:
    """One line per target of the issue, with the measured worst case."""
    settle = [r["settle_wall_s"] for r in rows]
    worst_settle = max(settle) if all(np.isfinite(settle)) else float("inf")  # inf: an edit never settled
    speed = max(r["peak_speed_ratio"] for r in rows)
    undo = [r["returned_mm"] for r in rows if np.isfinite(r["returned_mm"])]
    shape = [r["returned_x_mm"] for r in rows if np.isfinite(r.get("returned_x_mm", float("nan")))]
    gaps = []
    for r in rows:
        if np.isfinite(r["offline_error_mm"]) and np.isfinite(r["error_mm"]):
            allowed = max(0.1 * r["offline_error_mm"], 0.5)
            gaps.append((r["error_mm"] - r["offline_error_mm"], allowed, r["edit"]))
    slow = [r["edit"] for r in rows if not r["settle_wall_s"] <= 1.0]
    lines = [
        f"settles within 1 s: worst {worst_settle:.3f} s wall -> "
        + ("met" if not slow else f"NOT met for {len(slow)} edit(s): {'; '.join(slow)}"),
        f"peak joint speed / limit <= 1: worst {speed:.3f} -> {'met' if speed <= 1.0 + 1e-9 else 'NOT met'}",
    ]
    if undo:
        lines.append(f"undo/redo return to the earlier error within 0.1 mm: worst {max(undo):.3f} mm -> "
                     f"{'met' if max(undo) <= 0.1 else 'NOT met'}")
    if shape:
        lines.append(f"undo/redo return to the earlier shape within 0.1 mm: worst {max(shape):.3f} mm -> "
                     f"{'met' if max(shape) <= 0.1 else 'NOT met'}")
    if gaps:
        bad = [g for g in gaps if g[0] > g[1]]
        worst = max(gaps, key=lambda g: g[0] - g[1])
        lines.append(f"interactive error within 10 % (or 0.5 mm) of offline: worst excess {worst[0]:+.3f} mm "
                     f"({worst[2]}) -> {'met' if not bad else f'NOT met for {len(bad)} edit(s)'}")
    return lines
