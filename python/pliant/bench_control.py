"""``pliant bench control``: the shape-control benchmark cases (keep them the same across versions).

- sensitivity: dx/dtheta on the default bar by the analytic sensitivity vs central differences.
- fig5: the straight bar from theta0 to an S-shaped centre-line target (vertical S, 25 mm
  amplitude): time until the mean error is within 1% of its final value, per optimizer.
- fig4: the frame with four node targets (their equilibrium positions at a known configuration
  theta0 + 0.15 rad perturbation), same columns.
- retarget: after converging on fig5, the curve moved 2 cm up; time to reconverge.
- scaling: the fig5 case on bars of 1.5k, 12k and 93k tets (Gauss-Newton): time per iteration,
  to 1% of the final error, and the peak memory of a process running only that case.

Every optimizer row gives wall time, process CPU time and the CPU time of the thread that runs the
optimizer (the rest is the element loops' worker threads), all three of one call of
pliant.control.minimize as a user makes it, its physics check of the result included: the
solve that puts the scene back at its start is outside the clocks (medians of --repeats runs; iterations
and solves are the same each run), the statics factorizations per outer iteration, and the CPU time
per iteration over its physical limit: one factorization and the nq back-substitutions of dx/dtheta
(the least an iteration of a sensitivity-based method can cost), timed on the same mesh in the
same run.
- coarse to fine: the fig5 case on the 12k and 93k-tet bars optimized first on the default bar,
  then finished on the fine one (pliant.control.minimize_coarse_to_fine): whole time, wall and CPU,
  fine iterations and final error, beside the direct run's in the scaling rows.
"""

from __future__ import annotations

import json
import resource
import statistics
import sys
import time

import numpy as np

from . import control, scenes
from .control import time_to_1_percent
from .mesh import make_bar
from .scenes import s_curve

METHODS = ("gauss_newton", "lbfgs", "bfgs", "ipopt")


def physical_limit_ms(scene) -> float:
    """CPU ms of one factorization of the statics Hessian and the nq back-substitutions of
    dx/dtheta at the scene's current state (medians of 3)."""
    factor, back = [], []
    theta = scene.theta.copy()
    for k in range(3):
        scene.solve(theta + 1e-7 * (k + 1))  # a new state, so its factorization is made afresh
        summary = scene.core.last_summary
        factor.append(summary.factorization_seconds / max(1, summary.factorizations))
        c0 = time.process_time()
        scene.sensitivity()
        back.append(time.process_time() - c0)
    scene.solve(theta)
    return (statistics.median(factor) + statistics.median(back)) * 1e3


def timed(run, repeats: int, prepare=None):
    """(result of the last run, median wall s, median process CPU s, median CPU s of the calling
    thread alone) of `repeats` calls of run(), the three clocks around the same call: the calling
    thread runs the optimizer, the rest is the element loops' worker threads. With `prepare`,
    each run is run(prepare()), prepare() outside the clocks (e.g. the solve that puts the scene
    back at its start)."""
    walls, cpus, threads, r = [], [], [], None
    for _ in range(max(1, repeats)):
        ready = prepare() if prepare is not None else None
        w0, c0, t0 = time.perf_counter(), time.process_time(), time.thread_time()
        r = run(ready) if prepare is not None else run()
        cpus.append(time.process_time() - c0)
        threads.append(time.thread_time() - t0)
        walls.append(time.perf_counter() - w0)
    return r, statistics.median(walls), statistics.median(cpus), statistics.median(threads)


def _row(case, method, r, wall, cpu, limit_ms, extra=None, thread_cpu=None):
    per_it = cpu / max(1, r.iterations) * 1e3
    row = {"case": case, "method": method, "time_to_1pct_ms": time_to_1_percent(r) * 1e3,
           "total_ms": wall * 1e3, "cpu_ms": cpu * 1e3,
           "thread_cpu_ms": thread_cpu * 1e3 if thread_cpu is not None else "",
           "iterations": r.iterations, "statics_solves": r.statics_solves,
           "factorizations_per_iteration": r.factorizations / max(1, r.iterations),
           "cpu_ms_per_iteration": per_it, "limit_ms": limit_ms, "over_limit": per_it / limit_ms,
           "final_error_mm": r.mean_error_mm, "status": r.status.name}
    row.update(extra or {})
    return row


def fig5_start(scene):
    """The Fig. 5 case set up: the scene back at theta0 (a solve from wherever it was), the
    S-curve target. (centre-line term, objective)."""
    scene.solve(scene.theta0)
    centre = scene.centerline_target()
    centre.set_curve(s_curve(centre))
    return centre, scene.objective(centre)


def fig5_case(scene, method, max_iterations=200, start=None):
    """(result, centre-line term, objective) of Fig. 5 from fig5_start(scene), or from `start`
    (what it returned)."""
    centre, obj = start if start is not None else fig5_start(scene)
    return control.minimize(scene, obj, scene.theta0, method=method, max_iterations=max_iterations), centre, obj


def run(quick: bool = False, repeats: int = 3) -> list[dict]:
    rows = []
    bar = scenes.yumi_bar()
    # sensitivity vs finite differences
    bar.solve(bar.theta0)
    bar.sensitivity()
    t = []
    for _ in range(5 if not quick else 2):
        bar.solve(bar.theta0 + 1e-9 * len(t))  # a fresh state: the factorization is reused, as in the optimizer
        t0 = time.perf_counter()
        S = bar.sensitivity()
        t.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    F = bar.core.finite_difference_sensitivity(1e-6)
    t_fd = time.perf_counter() - t0
    err = float(np.max(np.linalg.norm(S - F, axis=0) / np.linalg.norm(F, axis=0)))
    rows.append({"case": "sensitivity dx/dtheta (1458 tets)", "method": "analytic vs central FD",
                 "time_to_1pct_ms": float(np.median(t)) * 1e3, "total_ms": t_fd * 1e3, "iterations": "",
                 "statics_solves": 28, "final_error_mm": "", "status": f"speed-up {t_fd / np.median(t):.0f}x, "
                 f"max column rel. difference {err:.1e}"})
    # fig 5 per optimizer
    repeats = 1 if quick else repeats
    bar.solve(bar.theta0)
    bar_limit = physical_limit_ms(bar)
    methods = METHODS if not quick else ("gauss_newton",)
    for m in methods:
        r, wall, cpu, own = timed(lambda start: fig5_case(bar, m, start=start)[0], repeats, lambda: fig5_start(bar))
        rows.append(_row("fig5 S-curve (bar)", m, r, wall, cpu, bar_limit, thread_cpu=own))
        if m == "gauss_newton":
            _, centre, obj = fig5_case(bar, m)
            centre.set_curve(s_curve(centre, lift=0.02))
            converged = bar.theta.copy()

            r2, wall, cpu, own = timed(lambda _: control.minimize(bar, obj, converged, method=m, max_iterations=200),
                                       repeats, lambda: bar.solve(converged))
            rows.append(_row("retarget +2 cm (bar)", m, r2, wall, cpu, bar_limit, thread_cpu=own))
    # fig 4 frame, four node targets
    frame = scenes.yumi_frame()
    theta_true = frame.theta0 + np.random.default_rng(4).uniform(-0.15, 0.15, 14)
    frame.solve(theta_true)
    X = frame.positions.copy()
    corners = [frame.nearest_node(p) for p in
               (X.mean(axis=0) + d for d in ([0.165, 0.165, 0], [0.165, -0.165, 0], [-0.165, 0.165, 0], [-0.165, -0.165, 0]))]
    frame.solve(frame.theta0)
    frame_limit = physical_limit_ms(frame)
    for m in methods:
        def fig4_start():
            frame.solve(frame.theta0)
            return frame.objective(frame.node_targets(corners, X[corners], weight=1e4))
        r, wall, cpu, own = timed(lambda obj: control.minimize(frame, obj, frame.theta0, method=m, max_iterations=200),
                                  repeats, fig4_start)
        rows.append(_row("fig4 frame, 4 node targets", m, r, wall, cpu, frame_limit, thread_cpu=own))
    return rows


def scaling_case(cells: int) -> dict:
    scene = scenes.yumi_bar(mesh=make_bar(cells))
    r, wall, cpu, own = timed(lambda start: fig5_case(scene, "gauss_newton", max_iterations=60 if cells < 12 else 25,
                                                      start=start)[0], 1, lambda: fig5_start(scene))
    limit = physical_limit_ms(scene)
    return _row(f"scaling fig5, {scene.mesh.num_tets} tets", "gauss_newton", r, wall, cpu, limit,
                {"ms_per_iteration": wall / max(1, r.iterations) * 1e3,
                 "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}, thread_cpu=own)


def coarse_to_fine_case(cells: int) -> dict:
    fine = scenes.yumi_bar(mesh=make_bar(cells))
    coarse = scenes.yumi_bar()

    def objective_for(scene):
        centre = scene.centerline_target()
        centre.set_curve(s_curve(centre))
        return scene.objective(centre)

    r = control.minimize_coarse_to_fine(fine, coarse, objective_for)
    return {"case": f"coarse to fine fig5, {fine.mesh.num_tets} tets", "method": "gauss_newton",
            "time_to_1pct_ms": "", "total_ms": r.wall_time * 1e3, "cpu_ms": r.cpu_time * 1e3,
            "iterations": f"{r.coarse.iterations} + {r.fine.iterations}",
            "statics_solves": r.coarse.statics_solves + r.fine.statics_solves, "final_error_mm": r.fine.mean_error_mm,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "status": f"{r.status.name} (fine start {r.fine_start})"}


COLUMNS = [
    ("case", "case", "{}"), ("method", "method", "{}"), ("time_to_1pct_ms", "to 1% ms", "{:.1f}"),
    ("total_ms", "total ms", "{:.1f}"), ("cpu_ms", "CPU ms", "{:.1f}"), ("thread_cpu_ms", "own thread CPU ms", "{:.1f}"),
    ("iterations", "iters", "{}"), ("statics_solves", "statics", "{}"),
    ("factorizations_per_iteration", "fact/iter", "{:.2f}"), ("ms_per_iteration", "ms/iter", "{:.1f}"),
    ("cpu_ms_per_iteration", "CPU ms/iter", "{:.2f}"), ("limit_ms", "limit ms", "{:.2f}"),
    ("over_limit", "x limit", "{:.1f}"), ("final_error_mm", "final error mm", "{:.4f}"),
    ("peak_rss_mb", "peak RSS MB", "{:.0f}"), ("status", "status", "{}"),
]

if __name__ == "__main__":
    if sys.argv[1] == "coarse-to-fine":
        print(json.dumps(coarse_to_fine_case(int(sys.argv[2]))))
    else:
        print(json.dumps(scaling_case(int(sys.argv[1]))))
