"""``pliant bench sweep``: batch-study throughput, in scenes per second, on LocalClusters of 1 and
2 workers measured in the same run (and the same tasks in this process without Dask, the
baseline the clusters' overhead is seen against).

The case stays the same across versions: the default bar (1458 tets) bent toward the Fig. 5 S by
Gauss-Newton, for 8 values of Young's modulus (4 with --quick). A scene is one task: building the
scene in its worker, solving it at theta0 and optimizing. Each cluster is started once (its start
is timed apart) and runs the study ``repeats`` times; the table gives medians of the study's wall
time and of its CPU time (the tasks' CPU in the workers, and this process's while it waits), and
the share of its cores' time the tasks had (well under 1 on a machine others are using).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

STUDY = """\
name: bench_sweep
scene: bar
job: {{s_curve: 0.025}}
optimizer: {{method: gauss_newton, max_iterations: 100}}
grid:
  youngs_modulus: {values}
"""
MODULI = [30e3, 40e3, 50e3, 60e3, 70e3, 80e3, 90e3, 100e3]  # Pa

COLUMNS = [
    ("case", "case", "{}"),
    ("tasks", "tasks", "{}"),
    ("start_s", "cluster start s", "{:.2f}"),
    ("study_wall_s", "study wall s", "{:.2f}"),
    ("task_cpu_s", "task CPU s", "{:.2f}"),
    ("client_cpu_s", "client CPU s", "{:.2f}"),
    ("scenes_per_s", "scenes/s", "{:.2f}"),
    ("cpu_s_per_scene", "CPU s/scene", "{:.3f}"),
    ("core_use", "core use", "{:.2f}"),
    ("speedup_vs_1_worker", "vs 1 worker", "{}"),
    ("failed", "failed", "{}"),
]


def _measure(study, repeats: int, cores: int, **where) -> dict:
    """Medians over ``repeats`` runs of the study; ``core_use`` is the tasks' CPU over the wall time
    of the ``cores`` they ran on: under 1 when other processes took those cores."""
    from .sweep import run_study

    walls, task_cpus, client_cpus, failed = [], [], [], 0
    for _ in range(repeats):
        c0 = time.process_time()
        r = run_study(study, plot=False, **where)
        client_cpus.append(time.process_time() - c0)
        walls.append(r.wall_s)
        task_cpus.append(sum(row["cpu_s"] for row in r.rows))
        failed += len(r.failed)
    wall = statistics.median(walls)
    return {"tasks": len(study.tasks), "study_wall_s": wall, "task_cpu_s": statistics.median(task_cpus),
            "client_cpu_s": statistics.median(client_cpus), "scenes_per_s": len(study.tasks) / wall,
            "cpu_s_per_scene": statistics.median(task_cpus) / len(study.tasks),
            "core_use": statistics.median(task_cpus) / (wall * cores), "failed": failed}


def run(repeats: int, quick: bool = False) -> list[dict]:
    from .sweep import load_study, local_client, run_study

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_sweep.yaml"
        path.write_text(STUDY.format(values=MODULI[:4] if quick else MODULI))
        study = load_study(path)
        rows = [{"case": "in this process, no Dask", "start_s": float("nan"), "speedup_vs_1_worker": "",
                 **_measure(study, repeats, 1, workers=0)}]
        for workers in (1, 2):
            t0 = time.perf_counter()
            with local_client(workers) as client:
                start = time.perf_counter() - t0
                # a first, untimed study warms the workers up (imports, the robot model), as the first
                # tasks of any study do
                run_study(study, client=client, plot=False)
                rows.append({"case": f"LocalCluster, {workers} worker{'s' if workers > 1 else ''}", "start_s": start,
                             **_measure(study, repeats, workers, client=client)})
    one = rows[1]["scenes_per_s"]
    rows[1]["speedup_vs_1_worker"] = "1.00"
    rows[2]["speedup_vs_1_worker"] = f"{rows[2]['scenes_per_s'] / one:.2f}"
    return rows
