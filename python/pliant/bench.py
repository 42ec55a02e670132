"""``pliant bench``: the benchmark table. Cases stay the same across versions so numbers compare.

statics: for the default bar (3 cells across, 1458 tets) and refinements of about 12k and 93k
tets, held at both ends: a cold solve from rest, a warm re-solve after a 1 mm lift of one end,
Newton iterations, one factorization of the same matrix, the share of assembly plus line
search in the iteration time, and the peak memory of a process running only that case.
"""

from __future__ import annotations

import csv
import json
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
    p.add_argument("suite", nargs="?", default="all", choices=["all", "statics", "stream"],
                   help="which benchmarks to run (default: all)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of streaming for the stream suite (default 60, 5 with --quick)")
    p.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                   help="stream suite: SCHED_FIFO priority of the socket threads (needs CAP_SYS_NICE)")
    p.add_argument("--csv", metavar="PATH", help="also write the table as CSV")
    p.add_argument("--quick", action="store_true", help="skip the largest case (for smoke tests)")
    p.add_argument("--repeats", type=int, default=7, help="timed repetitions per measurement (median)")
    p.add_argument("--case", type=int, help=argparse_suppress())


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS


def _statics_case(cells_across: int, repeats: int) -> dict:
    """One statics case, run in its own process so its peak memory is its own."""
    from .cli import _default_bar_body

    body = _default_bar_body(None, cells_across) if cells_across != 3 else _default_bar_body(None, None)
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


def run_statics(sizes, repeats: int) -> list[dict]:
    rows = []
    for n in sizes:
        out = subprocess.run(
            [sys.executable, "-m", "pliant.bench", "--case", str(n), "--repeats", str(repeats)],
            capture_output=True, text=True, check=False,
        )
        if out.returncode != 0:
            raise RuntimeError(f"statics case {n} failed:\n{out.stderr.strip()}")
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(f"  done: bar {n}x{n}", file=sys.stderr, flush=True)
    return rows


def print_table(rows: list[dict]) -> None:
    heads = [h for _, h, _ in COLUMNS]
    cells = [[fmt.format(r[k]) for k, _, fmt in COLUMNS] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    print("  ".join(h.rjust(w) for h, w in zip(heads, widths)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, widths)))


def main(args) -> int:
    if getattr(args, "case", None) is not None:
        print(json.dumps(_statics_case(args.case, args.repeats)))
        return 0
    if args.suite == "stream":
        from .stream import benchmark as stream_benchmark

        return stream_benchmark.main(args)
    sizes = STATICS_SIZES[:-1] if args.quick else STATICS_SIZES
    print(f"pliant bench statics ({'quick' if args.quick else 'full'}; median of {args.repeats})", flush=True)
    rows = run_statics(sizes, args.repeats)
    print_table(rows)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[k for k, _, _ in COLUMNS])
            w.writeheader()
            w.writerows(rows)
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
