"""``pliant bench``: the benchmark table. Cases stay the same across versions so numbers compare.

statics: for the default bar (3 cells across, 1458 tets) and refinements of about 12k and 93k
tets, held at both ends: a cold solve from rest, a warm re-solve after a 1 mm lift of one end,
Newton iterations, one factorization of the same matrix, the share of assembly plus line
search in the iteration time, and the peak memory of a process running only that case.
"""

from __future__ import annotations

import csv
import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

STATICS_SIZES = (3, 6, 12)  # cells across the bar section

COLUMNS = [
    ("case", "case", "{}"),
    ("tets", "tets", "{}"),
    ("dofs", "dofs", "{}"),
    ("cold_ms", "cold solve ms", "{:.2f}"),
    ("cold_iters", "cold iters", "{}"),
    ("warm_ms", "warm re-solve ms", "{:.2f}"),
    ("warm_iters", "warm iters", "{}"),
    ("factor_ms", "1 factorization ms", "{:.2f}"),
    ("iter_ms", "ms / iteration", "{:.2f}"),
    ("assembly_ls_share", "assembly+LS share", "{:.2f}"),
    ("peak_rss_mb", "peak RSS MB", "{:.1f}"),
    ("linear_solver", "linear solver", "{}"),
]


def add_arguments(p) -> None:
    p.add_argument("suite", nargs="?", default="all", choices=["all", "statics", "kinematics", "control", "interactive", "calibrate", "sweep", "stream"],
                   help="which benchmarks to run (default: all)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of streaming for the stream suite (default 60, 5 with --quick)")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                   help="stream suite: SCHED_FIFO priority of the socket threads (needs CAP_SYS_NICE)")
    p.add_argument("--faults", action="store_true",
                   help="stream suite: the fault table (each network, host and controller fault of issue 10; "
                        "nominal rows with and without SCHED_FIFO, priority --realtime-priority or 20)")
    p.add_argument("--csv", metavar="PATH", help="also write the table as CSV")
    p.add_argument("--quick", action="store_true", help="skip the largest case (for smoke tests)")
    p.add_argument("--repeats", type=int, default=7, help="timed repetitions per measurement (median)")
    p.add_argument("--case", type=int, help=argparse_suppress())


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS


def _statics_case(cells_across: int, repeats: int) -> dict:
    """One statics case, run in its own process so its peak memory is its own."""
    from .mesh import default_bar, make_bar
    from .scenes import anchored_bar

    body = anchored_bar(make_bar(cells_across) if cells_across != 3 else default_bar())
    rest = np.ascontiguousarray(body.mesh.rest_positions)
    anchors = body.anchors[0]
    targets0 = np.array(anchors.targets)
    right = targets0[:, 0] > 0

    cold_t, cold = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        s = body.solve(start=rest)
        cold_t.append(time.perf_counter() - t0)
        cold = s
    if not cold.converged:
        raise RuntimeError(f"cold solve failed: {cold.brief_report()}")

    warm_t, warm_iters = [], []
    for r in range(max(1, repeats)):
        lifted = targets0.copy()
        lifted[right, 2] += 0.001 * (1 + (r % 2))  # alternate 1 mm and 2 mm so each is a real move
        anchors.set_targets(lifted)
        t0 = time.perf_counter()
        s = body.solve()
        warm_t.append(time.perf_counter() - t0)
        warm_iters.append(s.iterations)
        if not s.converged:
            raise RuntimeError(f"warm solve failed: {s.brief_report()}")
    anchors.set_targets(targets0)

    iter_time = cold.time_seconds / max(1, cold.factorizations)
    share = (cold.assembly_seconds + cold.line_search_seconds) / cold.time_seconds
    return {
        "case": f"bar {cells_across}x{cells_across}",
        "tets": body.mesh.num_tets,
        "dofs": 3 * body.mesh.num_nodes,
        "cold_ms": statistics.median(cold_t) * 1e3,
        "cold_iters": cold.iterations,
        "warm_ms": statistics.median(warm_t) * 1e3,
        "warm_iters": max(warm_iters),
        "factor_ms": cold.factorization_seconds / cold.factorizations * 1e3,
        "iter_ms": iter_time * 1e3,
        "assembly_ls_share": share,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "linear_solver": body.solver.linear_solver,
    }


def run_case_in_subprocess(module_args: list[str], label: str) -> dict:
    """Run one benchmark case as `python -m <module_args>` (so its peak memory is its own) and
    return the JSON dict it prints last."""
    out = subprocess.run([sys.executable, "-m", *module_args], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{label} failed:\n{out.stderr.strip()}")
    print(f"  done: {label}", file=sys.stderr, flush=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_control_scaling(quick: bool = False) -> list[dict]:
    """The control benchmark's scaling cases (pliant.bench_control.scaling_case), one process each."""
    sizes = (3, 6) if quick else (3, 6, 12)
    return ([run_case_in_subprocess(["pliant.bench_control", str(c)], f"scaling {c}x{c}") for c in sizes]
            + [run_case_in_subprocess(["pliant.bench_control", "coarse-to-fine", str(c)], f"coarse to fine {c}x{c}")
               for c in sizes[1:]])


def run_statics(sizes, repeats: int) -> list[dict]:
    return [run_case_in_subprocess(["pliant.bench", "--case", str(n), "--repeats", str(repeats)], f"bar {n}x{n}")
            for n in sizes]


KINEMATICS_COLUMNS = [
    ("case", "case", "{}"),
    ("implementation", "implementation", "{}"),
    ("fk_us", "FK us", "{:.2f}"),
    ("fk_frames_us", "FK + 2 frame J us", "{:.2f}"),
    ("fk_frames_cpu_us", "(CPU us)", "{:.2f}"),
    ("points_jacobian_us", "100-point J us", "{:.2f}"),
    ("ratio_vs_pinocchio", "time / Pinocchio", "{}"),
    ("fk_max_difference", "FK max |diff|", "{}"),
]


def run_kinematics(repeats: int) -> list[dict]:
    """FK of all links + the Jacobians of both grasp frames + a 100-point Jacobian on YuMi, timed
    in C++ (median microseconds); with Pinocchio installed, the same URDF in Pinocchio side by side
    (timed through its Python bindings, like ours in the "python" row)."""
    from . import robots
    from ._core import kinematics as kin

    yumi = robots.yumi()
    q = yumi.configurations["reference"]
    links = [yumi.link_index(n) for n in yumi.GRASP_LINKS.values()]
    pts = np.random.default_rng(0).uniform(-0.01, 0.01, size=(100, 3))
    n = max(2000, repeats * 2000)
    cpp = kin.benchmark_kinematics(yumi.model, q, links, links[0], pts, n)
    rows = [{"case": "yumi 14 dof", "implementation": "pliant (C++ loop)", **cpp, "ratio_vs_pinocchio": "",
             "fk_max_difference": ""}]

    data = kin.RobotData(yumi.model)
    # every call gets the other of two configurations, so that the Robot's FK cache (per q) never
    # spares an FK: each row times one FK and two frame Jacobians
    two_q = [q, q + 1e-3]
    turn = [0]

    def next_q():
        turn[0] ^= 1
        return two_q[turn[0]]

    def ours():
        qi = next_q()
        kin.forward_kinematics(yumi.model, data, qi)
        for link in links:
            kin.frame_jacobian(yumi.model, data, link)

    grasp = list(yumi.GRASP_LINKS.values())

    def public():
        # what a user writes: the public Robot, q in every call (FK runs once per new q)
        qi = next_q()
        yumi.forward_kinematics(qi)
        for name in grasp:
            yumi.frame_jacobian(qi, name)

    def one_call():
        # the same through the public Robot's one-call form
        yumi.kinematics(next_q(), grasp)

    fns = {"ours": ours, "public": public, "one_call": one_call}
    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    if pin is not None:
        model = pin.buildModelFromUrdf(yumi.source)
        pdata = model.createData()
        names = [model.names[i] for i in range(1, model.njoints)]
        if names != yumi.joint_names:
            raise RuntimeError(f"Pinocchio orders the joints differently: {names}")
        frames = [model.getFrameId(n) for n in yumi.GRASP_LINKS.values()]

        def theirs():
            pin.computeJointJacobians(model, pdata, next_q())
            pin.updateFramePlacements(model, pdata)
            for f in frames:
                pin.getFrameJacobian(model, pdata, f, pin.LOCAL_WORLD_ALIGNED)

        fns["pinocchio"] = theirs
    times = _median_call_us(fns, n // 4)
    for key, label in (("ours", "pliant (private _core calls)"), ("public", "pliant Robot API (public)"),
                       ("one_call", "pliant Robot.kinematics (one call)")):
        wall, cpu = times[key]
        rows.append({"case": "yumi 14 dof", "implementation": label, "fk_us": float("nan"), "fk_frames_us": wall,
                     "fk_frames_cpu_us": cpu, "points_jacobian_us": float("nan"),
                     "ratio_vs_pinocchio": "pinocchio not installed (pip install pin)" if pin is None else
                     f"{wall / times['pinocchio'][0]:.2f}", "fk_max_difference": ""})
    if pin is None:
        return rows
    pin.forwardKinematics(model, pdata, q)
    pin.updateFramePlacements(model, pdata)
    ours_T = yumi.forward_kinematics(q)
    diff = max(np.abs(pdata.oMf[model.getFrameId(name)].homogeneous - ours_T[i]).max()
               for i, name in enumerate(yumi.link_names))
    t_pin, cpu_pin = times["pinocchio"]
    rows.append({"case": "yumi 14 dof", "implementation": f"pinocchio {pin.__version__} (Python calls)",
                 "fk_us": float("nan"), "fk_frames_us": t_pin, "fk_frames_cpu_us": cpu_pin, "points_jacobian_us": float("nan"),
                 "ratio_vs_pinocchio": "1.00", "fk_max_difference": f"{diff:.1e}"})
    return rows


def _median_call_us(fns: dict, n: int) -> dict:
    """Per function, the median over 9 rounds of the wall and the CPU microseconds per call. The
    functions take turns within each round, so that load from other processes on a shared
    machine falls on all of them alike; the CPU time shows when a wall time was inflated."""
    for fn in fns.values():
        for _ in range(100):
            fn()
    wall: dict = {k: [] for k in fns}
    cpu: dict = {k: [] for k in fns}
    for _ in range(9):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n):
                fn()
            wall[k].append((time.perf_counter() - t0) / n * 1e6)
            cpu[k].append((time.process_time() - c0) / n * 1e6)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in fns}


def print_table(rows: list[dict], columns=COLUMNS) -> None:
    heads = [h for _, h, _ in columns]
    cells = [[_fmt(fmt, r.get(k, "")) for k, _, fmt in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    print("  ".join(h.rjust(w) for h, w in zip(heads, widths)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, widths)))


def _fmt(fmt: str, value) -> str:
    if isinstance(value, float) and np.isnan(value):
        return "-"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def write_csv(path, rows: list[dict], columns) -> None:
    with open(path, "a" if path in _written else "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["suite"] + [k for k, _, _ in columns], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    _written.add(path)


_written: set = set()


def main(args) -> int:
    if args.repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise ValueError(f"--duration must be a positive number of seconds, got {args.duration}")
    if getattr(args, "case", None) is not None:
        print(json.dumps(_statics_case(args.case, args.repeats)))
        return 0
    if args.suite == "stream":
        from .stream import benchmark as stream_benchmark

        return stream_benchmark.main(args)
    suites = ["statics", "kinematics", "control", "interactive", "calibrate", "sweep"] if args.suite == "all" else [args.suite]
    for suite in suites:
        if suite == "statics":
            sizes = STATICS_SIZES[:-1] if args.quick else STATICS_SIZES
            print(f"pliant bench statics ({'quick' if args.quick else 'full'}; median of {args.repeats})", flush=True)
            rows, columns = run_statics(sizes, args.repeats), COLUMNS
        elif suite == "kinematics":
            print("pliant bench kinematics (median microseconds per call)", flush=True)
            rows, columns = run_kinematics(1 if args.quick else 5), KINEMATICS_COLUMNS
        elif suite == "calibrate":
            from . import bench_calibrate

            repeats = 1 if args.quick else args.repeats
            print(f"pliant bench calibrate (fit E, nu, rho and a grip offset to 20 markers at 3 poses on the default "
                  f"bar; median of {repeats}, see pliant.bench_calibrate)", flush=True)
            rows, columns = bench_calibrate.run(repeats), bench_calibrate.COLUMNS
        elif suite == "interactive":
            from . import bench_interactive

            repeats = 1 if args.quick else 3
            print(f"pliant bench interactive (a scripted GUI session on the default bar; median of {repeats}, "
                  "see pliant.bench_interactive)", flush=True)
            rows, columns = bench_interactive.run(repeats), bench_interactive.COLUMNS
        elif suite == "sweep":
            from . import bench_sweep

            repeats = 1 if args.quick else min(args.repeats, 3)
            print(f"pliant bench sweep (batch-study throughput on Dask; median of {repeats}, see "
                  "pliant.bench_sweep)", flush=True)
            rows, columns = bench_sweep.run(repeats, args.quick), bench_sweep.COLUMNS
        else:
            from . import bench_control

            print("pliant bench control (shape control; see pliant.bench_control for the cases)", flush=True)
            rows = bench_control.run(args.quick, min(args.repeats, 3)) + run_control_scaling(args.quick)
            columns = bench_control.COLUMNS
        for r in rows:
            r["suite"] = suite
        print_table(rows, columns)
        if suite == "interactive":
            for line in bench_interactive.verdicts(rows):
                print("  " + line)
        print()
        if args.csv:
            from .outputs import writing

            with writing("--csv", args.csv):
                write_csv(args.csv, rows, columns)
    if args.csv:
        print(f"wrote {args.csv}")
    if args.suite == "all":
        import argparse

        from .stream import benchmark as stream_benchmark

        stream_csv = str(Path(args.csv).with_name(Path(args.csv).stem + "_stream.csv")) if args.csv else None
        return stream_benchmark.main(argparse.Namespace(**{**vars(args), "csv": stream_csv}))
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m pliant.bench")
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
