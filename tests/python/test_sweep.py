"""Batch studies (pliant.sweep, ``pliant sweep``): study files read with line-numbered errors,
grids and seeded samples expanded, tasks run on a LocalCluster of 2 workers with a failing task's
error in its row, a worker killed mid-study (its tasks rerun, every row present and equal to a
serial run), and Ctrl-C cancelling the CLI's study with the rows done kept."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pliant import sweep

ROOT = Path(__file__).resolve().parents[2]
#: the columns that differ between two runs of one task: where and how long it ran
RUN_COLUMNS = {"wall_s", "cpu_s", "worker"}
#: a small bar (2 cells across, 432 tets) lifted 1 cm in the middle: a task takes a fraction of a second
SMALL = "scene: bar\njob: {lift: 0.01}\noptimizer: {method: gauss_newton, max_iterations: 30}\n"


def write_study(tmp_path, text: str, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def same_results(rows_a, rows_b) -> list:
    """The (task, column) pairs whose values differ, times and workers aside (NaN, and None as
    Parquet's null, are the same missing value)."""
    missing = lambda v: v is None or (isinstance(v, float) and math.isnan(v))  # noqa: E731
    diff = []
    assert [r["task"] for r in rows_a] == [r["task"] for r in rows_b]
    for a, b in zip(rows_a, rows_b):
        for k in a:
            if k in RUN_COLUMNS:
                continue
            va, vb = a[k], b.get(k)
            if not (va == vb or (missing(va) and missing(vb))):
                diff.append((a["task"], k, va, vb))
    return diff


# --- reading study files ------------------------------------------------------------------------
BAD_STUDIES = [
    # (text, line, words the message names)
    ("scene: bar\njob: {lift: 0.01}\ngrid: {youngs_modulus: [1]}\nworkers: 2\n", 4, "unknown key 'workers'"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  youngs_modulus: [1]\n  stiffnes: [3]\n", 5, "unknown parameter 'stiffnes'"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  youngs_modulus: []\n", 4, "youngs_modulus is an empty list"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  youngs_modulus: [1e3, soft]\n", 4, "youngs_modulus must be a finite number"),
    ("scene: bar\njob: {lift: 0.01}\nrandom:\n  samples: 3\n  density: {uniform: [30, 50]}\n", 4, "random needs seed"),
    ("scene: bar\njob: {lift: 0.01}\nrandom:\n  samples: 3\n  seed: 1\n  youngs_modulus: {log_uniform: [0, 5]}\n",
     6, "log_uniform needs positive bounds"),
    ("scene: bar\njob: {lift: 0.01}\nrandom:\n  samples: 3\n  seed: 1\n  cells_across: {uniform: [2, 4]}\n",
     6, "cells_across takes a list"),
    ("scene: frame\njob: {lift: 0.01}\ngrid:\n  cells_across: [2, 3]\n", 4, "cells_across replaces the bar"),
    ("scene: frame\njob: {s_curve: 0.02}\ngrid: {density: 40}\n", 2, "the frame takes a lift job"),
    ("scene: bar\njob: {lift: 0.01, s_curve: 0.02}\ngrid: {density: 40}\n", 2, "exactly one of"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  method: [gauss_newton, newton]\n", 4, "method must be one of"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  s_curve: [0.01]\n", 4, "this study's job is lift"),
    ("job: {sequence: missing.yaml}\ngrid: {density: 40}\n", 1, "does not exist"),
    ("scene: bar\njob: {lift: 0.01}\noptimizer: {max_iterations: 2.5}\ngrid: {density: 40}\n", 3,
     "max_iterations must be a whole number"),
    ("scene: bar\njob: {lift: 0.01}\ngrid:\n  density: " + str(list(range(1, 51))) + "\n  youngs_modulus: "
     + str(list(range(1, 51))) + "\n  poisson_ratio: " + str(list(range(41))) + "\n", 3,
     "the grid makes 102,500 tasks"),
    ("scene: bar\njob: {lift: 0.01}\n", 1, "exactly one of 'grid'"),
]


@pytest.mark.parametrize("text, line, words", BAD_STUDIES, ids=[w for _, _, w in BAD_STUDIES])
def test_bad_study_files_name_the_line_and_key(tmp_path, text, line, words):
    p = write_study(tmp_path, text)
    with pytest.raises(sweep.StudyError) as e:
        sweep.load_study(p)
    assert str(e.value).startswith(f"{p}:{line}: "), str(e.value)
    assert words in str(e.value)


def test_a_sequence_study_refuses_a_scene_of_its_own(tmp_path):
    seq = ROOT / "meshes" / "sequences" / "fig4_frame.yaml"
    p = write_study(tmp_path, f"scene: bar\njob: {{sequence: {seq}}}\ngrid: {{density: 40}}\n")
    with pytest.raises(sweep.StudyError, match=r":1: a sequence names its scene"):
        sweep.load_study(p)


def test_grid_is_every_combination_in_the_order_written(tmp_path):
    p = write_study(tmp_path, SMALL + "grid:\n  youngs_modulus: [40e3, 60e3]\n  poisson_ratio: [0.3, 0.35, 0.4]\n"
                    "  cells_across: 2\n")
    study = sweep.load_study(p)
    points = [(t["parameters"]["youngs_modulus"], t["parameters"]["poisson_ratio"]) for t in study.tasks]
    assert points == [(40e3, 0.3), (40e3, 0.35), (40e3, 0.4), (60e3, 0.3), (60e3, 0.35), (60e3, 0.4)]
    assert [t["task"] for t in study.tasks] == list(range(6))
    assert all(t["parameters"]["cells_across"] == 2 and t["job"] == {"lift": 0.01} for t in study.tasks)
    assert study.varied == ["youngs_modulus", "poisson_ratio"]
    assert study.columns[:4] == ["task", "youngs_modulus", "poisson_ratio", "cells_across"]
    assert len([c for c in study.columns if c.endswith("_rad")]) == 14


def test_random_sample_is_drawn_from_its_seed(tmp_path):
    text = SMALL + ("random:\n  samples: 50\n  seed: SEED\n  youngs_modulus: {log_uniform: [25e3, 100e3]}\n"
                    "  poisson_ratio: {uniform: [0.25, 0.45]}\n  cells_across: [2, 3]\n")
    a, b, c = (sweep.load_study(write_study(tmp_path, text.replace("SEED", str(s)), f"s{i}.yaml"))
               for i, s in enumerate((7, 7, 8)))
    values = lambda s, k: np.array([t["parameters"][k] for t in s.tasks])  # noqa: E731
    assert np.array_equal(values(a, "youngs_modulus"), values(b, "youngs_modulus"))
    assert not np.array_equal(values(a, "youngs_modulus"), values(c, "youngs_modulus"))
    E, nu = values(a, "youngs_modulus"), values(a, "poisson_ratio")
    assert E.min() >= 25e3 and E.max() <= 100e3 and nu.min() >= 0.25 and nu.max() <= 0.45
    assert set(values(a, "cells_across")) == {2, 3}
    # log-uniform: as many samples below the geometric middle (50 kPa) as above it, roughly
    assert 15 <= int(np.sum(E < 50e3)) <= 35


def test_a_sequence_job_settles_its_steps_in_turn(tmp_path):
    """A one-step sequence (the S) gives the row the s_curve job gives, by another code path; a
    second step starts where the first left the scene, its targets added to the first's."""
    opt = "optimizer: {method: gauss_newton, max_iterations: 30}\ngrid: {cells_across: 2}\n"
    write_study(tmp_path, "steps:\n  - {at: 0, centerline: {s_curve: 0.02}}\n", "s.yaml")
    write_study(tmp_path, "steps:\n  - {at: 0, centerline: {s_curve: 0.02}}\n"
                "  - {at: 1, targets: [{near: [0.45, 0.0, 0.35], offset: [0, 0, 0.005]}]}\n", "two.yaml")
    one = sweep.run_task(sweep.load_study(write_study(tmp_path, "job: {sequence: s.yaml}\n" + opt, "a.yaml")).tasks[0])
    s_curve = sweep.run_task(sweep.load_study(write_study(tmp_path, "scene: bar\njob: {s_curve: 0.02}\n" + opt,
                                                          "b.yaml")).tasks[0])
    assert one["status"] == "converged" and same_results([one], [s_curve]) == []
    two = sweep.run_task(sweep.load_study(write_study(tmp_path, "job: {sequence: two.yaml}\n" + opt, "c.yaml")).tasks[0])
    assert two["status"] != "error", two["message"]
    assert two["iterations"] > one["iterations"] and two["final_error_mm"] != one["final_error_mm"]


# --- running on a LocalCluster of 2 workers -----------------------------------------------------
@pytest.fixture(scope="module")
def client():
    """The cluster a study makes (pliant.sweep.local_client), shared by the tests of this module."""
    with sweep.local_client(2) as c:
        yield c


def _environment(keys):
    return {k: os.environ.get(k) for k in keys}


def test_workers_run_one_thread_each_without_a_fixed_malloc_trim(client):
    """Each worker keeps the BLAS, OpenMP and pliant's loops on one thread, and glibc's malloc
    thresholds dynamic (dask's default MALLOC_TRIM_THRESHOLD_ cost 25-30 % more CPU per task)."""
    keys = list(sweep.WORKER_ENVIRONMENT) + ["MALLOC_TRIM_THRESHOLD_"]
    seen = client.run(_environment, keys)
    assert len(seen) == 2
    assert all(env == {**sweep.WORKER_ENVIRONMENT, "MALLOC_TRIM_THRESHOLD_": None} for env in seen.values())


def test_a_failing_task_has_its_error_in_the_table_and_the_rest_finish(client, tmp_path):
    p = write_study(tmp_path, SMALL + "grid:\n  poisson_ratio: [0.3, 0.5]\n  youngs_modulus: [40e3, 60e3]\n"
                    "  cells_across: 2\n")
    study = sweep.load_study(p)
    seen = []
    result = sweep.run_study(study, out=tmp_path / "out", client=client, progress=lambda r, d, n: seen.append((d, n)))
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert [r["task"] for r in result.rows] == [0, 1, 2, 3]
    bad = [r for r in result.rows if r["poisson_ratio"] == 0.5]
    good = [r for r in result.rows if r["poisson_ratio"] == 0.3]
    assert [r["status"] for r in bad] == ["error", "error"]
    assert all("poisson_ratio must lie in (-1, 0.5)" in r["message"] and math.isnan(r["final_error_mm"]) for r in bad)
    assert [r["status"] for r in good] == ["converged", "converged"]
    assert all(r["message"] == "" and 0 <= r["final_error_mm"] < 0.5 and r["iterations"] > 0 for r in good)
    assert all(r["worker"].startswith("tcp://") for r in result.rows)
    # the table on disk: CSV in task order, Parquet with the same values, the plot
    with open(result.files["csv"]) as f:
        table = list(csv.DictReader(f))
    assert [int(r["task"]) for r in table] == [0, 1, 2, 3] and list(table[0]) == study.columns
    assert table[2]["status"] == "error" and table[2]["final_error_mm"] == ""  # nu = 0.5, E = 40 kPa
    assert float(table[0]["yumi_joint_1_l_rad"]) == result.rows[0]["yumi_joint_1_l_rad"]
    import pyarrow.parquet as pq

    parquet = pq.read_table(result.files["parquet"]).to_pylist()
    assert same_results(result.rows, parquet) == []
    assert result.files["png"].stat().st_size > 10_000
    # the same tasks one after another in this process give the same rows
    assert same_results(result.rows, [sweep.run_task(t) for t in study.tasks]) == []


def test_a_running_cluster_is_used_through_its_scheduler_address(client, tmp_path):
    """--scheduler: the study connects to the cluster, checks its workers run this pliant, and
    its tasks run there."""
    p = write_study(tmp_path, SMALL + "grid:\n  youngs_modulus: [40e3, 60e3]\n  cells_across: 2\n")
    result = sweep.run_study(p, scheduler=client.scheduler.address)
    assert [r["status"] for r in result.rows] == ["converged", "converged"]
    assert {r["worker"] for r in result.rows} <= set(client.scheduler_info()["workers"])


def test_an_unreachable_scheduler_is_named(tmp_path):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    p = write_study(tmp_path, SMALL + "grid: {cells_across: 2}\n")
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}), \
            pytest.raises(RuntimeError, match=f"cannot reach the Dask scheduler at {address}"):
        sweep.run_study(p, scheduler=address)


def test_a_worker_killed_mid_study_has_its_tasks_rerun(client, tmp_path):
    p = write_study(tmp_path, SMALL + "grid:\n  youngs_modulus: [30e3, 40e3, 50e3, 60e3, 70e3, 80e3]\n"
                    "  cells_across: 2\n")
    study = sweep.load_study(p)
    killed = {}

    def kill_a_busy_worker(row, done, total):
        if killed:
            return
        busy = {w: keys for w, keys in client.processing().items() if keys}
        if not busy:
            return  # both between tasks: try again at the next row
        victim = sorted(busy)[0]
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        killed.update(worker=victim, keys=set(busy[victim]))

    result = sweep.run_study(study, client=client, progress=kill_a_busy_worker)
    assert killed, "no worker was busy when a row arrived"
    rerun = [r for r in result.rows if sweep._task_key(study, study.tasks[r["task"]]) in killed["keys"]]
    assert rerun and all(r["worker"] != killed["worker"] and r["status"] == "converged" for r in rerun)
    assert [r["task"] for r in result.rows] == list(range(6))
    assert same_results(result.rows, [sweep.run_task(t) for t in study.tasks]) == []
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the killed worker


# --- the command --------------------------------------------------------------------------------
def test_cli_bad_study_is_one_line_and_exit_2(tmp_path):
    p = write_study(tmp_path, "scene: bar\njob: {lift: 0.01}\ngrid:\n  youngs_modulus: [1e3, soft]\n")
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "sweep", str(p)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{p}:4: youngs_modulus must be a finite number" in r.stderr


def test_cli_ctrl_c_cancels_and_keeps_the_rows_done(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C sends it: the command stops
    with exit code 130, the rows done are in the CSV and Parquet, and no worker is left."""
    p = write_study(tmp_path, SMALL + "grid:\n  youngs_modulus: " + str([30e3 + 2e3 * k for k in range(20)])
                    + "\n  cells_across: 2\n")
    prefix = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pliant.cli", "sweep", str(p), "--workers", "1", "--out",
                             str(prefix)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    rows = lambda: (prefix.with_suffix(".csv").read_text().count("\n") - 1  # noqa: E731
                    if prefix.with_suffix(".csv").is_file() else 0)
    while rows() < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in out and "Traceback" not in err
    with open(prefix.with_suffix(".csv")) as f:
        table = list(csv.DictReader(f))
    assert 2 <= len(table) < 20 and all(r["status"] == "converged" for r in table)
    import pyarrow.parquet as pq

    assert pq.read_table(prefix.with_suffix(".parquet")).num_rows == len(table)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # the cluster's processes end with the command
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        pytest.fail("processes of the study's cluster outlived the command")
