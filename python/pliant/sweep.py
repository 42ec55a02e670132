"""Batch studies on Dask: a grid or a random sample over material values, meshes, targets,
posing sequences and optimizer options, each point an independent task (``pliant sweep STUDY.yaml``,
:func:`run_study`).

Study file (SI units; paths relative to the file)::

    name: bar_stiffness          # names nothing but the study (default: the file's stem)
    scene: bar                   # bar | frame | a scene file (.yaml); not with a sequence job,
                                 # whose sequence names its scene
    job: {s_curve: 0.025}        # exactly one of: {s_curve: AMPLITUDE} (the Fig. 5 S, bars),
                                 # {lift: HEIGHT} (the node nearest the object's middle lifted),
                                 # {sequence: SEQ.yaml} (a posing sequence, each step settled)
    optimizer: {method: gauss_newton, max_iterations: 100}   # every task's defaults
    grid:                        # every combination, in the order written ...
      youngs_modulus: [30e3, 50e3, 70e3]
      poisson_ratio: [0.3, 0.4]
      density: 40                # one value: the same for every task
    # random:                    # ... or a random sample
    #   samples: 20
    #   seed: 1                  # required: the same seed draws the same tasks
    #   youngs_modulus: {uniform: [25e3, 75e3]}    # or {log_uniform: [lo, hi]}
    #   cells_across: [2, 3, 4]  # a list: one of its values, each equally likely

Parameters (keys of ``grid`` and ``random``): ``youngs_modulus`` (Pa), ``poisson_ratio``,
``density`` (kg/m^3), for every region of an object of several materials, or one region's as
``youngs_modulus_<region>`` (scene files with ``regions:``), the values not given being the
scene's; ``cells_across`` (a generated bar with that many cells across) or
``mesh`` (a bar mesh file), bar scenes only; the job's own value (``s_curve`` or ``lift`` in m,
or ``sequence`` files); ``method`` and any :class:`pliant.control.OptimizerOptions` field
(``max_iterations``, ``error_tolerance``, ...).

What is checked when the study is read (a :class:`StudyError` naming the file, the line and
the key): keys, types, files, optimizer and parameter names, the sequences themselves. What
the library checks where a value is used (a Poisson ratio of 0.5, a negative tolerance) is
checked in the task: its row carries the message and the rest of the study runs on.

Each task is a small dict of plain values (the scene is built in the worker, nothing large is
sent) and a pure function of it: :func:`run_task` gives the same row wherever and however often
it runs (its times and worker aside). A sequence job therefore settles each step in turn with
:func:`pliant.control.minimize` from where the previous step left the scene, instead of running
the real-time controller of ``pliant pose``, whose result depends on the machine's timing.
A worker lost mid-study (killed, out of memory) has its tasks run again by the scheduler on
another worker; a task that takes down ``distributed.scheduler.allowed-failures`` + 1 workers
(3 by default) is given up, and its row says so.
"""

from __future__ import annotations

import csv
import itertools
import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from . import yaml_input
from .statics import MATERIAL_PARAMETERS, region_parameter

__all__ = ["Study", "StudyError", "StudyInterrupted", "StudyResult", "load_study", "run_study", "run_task",
           "plot_summary", "local_client", "write_table", "WORKER_ENVIRONMENT", "RESULT_COLUMNS"]


class StudyError(ValueError):
    """A malformed study file: the message names the file, the line and the offending key or value."""


_err, _number, _point, _mapping, _check_keys, _file = yaml_input.raising(StudyError)
_py = yaml_input.value

TOP_KEYS = {"name", "scene", "job", "optimizer", "grid", "random"}
JOB_KEYS = {"s_curve", "lift", "sequence"}
MESH_PARAMETERS = ("cells_across", "mesh")
#: OptimizerOptions fields a study may set, by type (the method is a name)
FLOAT_OPTIONS = ("gradient_tolerance", "relative_tolerance", "error_tolerance", "time_limit", "max_step",
                 "armijo", "initial_damping", "max_acceleration_ratio")
INT_OPTIONS = ("max_iterations", "lbfgs_memory", "max_line_search_steps")
FLOAT_PARAMETERS = MATERIAL_PARAMETERS + ("s_curve", "lift") + FLOAT_OPTIONS
INT_PARAMETERS = ("cells_across",) + INT_OPTIONS
FILE_PARAMETERS = ("mesh", "sequence")
PARAMETERS = FLOAT_PARAMETERS + INT_PARAMETERS + FILE_PARAMETERS + ("method",)
DISTRIBUTIONS = {"uniform", "log_uniform"}
#: most tasks one study may hold: a grid whose product is larger is a mistake, not a study
MAX_TASKS = 100_000

#: the columns every row has after its parameters and before its joint angles
RESULT_COLUMNS = ("status", "final_error_mm", "iterations", "statics_solves", "wall_s", "cpu_s")

#: the environment each worker process of the LocalCluster starts with: one task runs on one
#: core, so the BLAS, OpenMP and pliant's element loops stay on one thread each (N workers on N
#: cores, not N x N threads fighting for them). It replaces dask's default, which also sets
#: MALLOC_TRIM_THRESHOLD_=65536: that fixes glibc's mmap threshold at 128 KiB, so every large
#: matrix is mapped and unmapped afresh, and a task of the default bar took 12x the page faults
#: and 25-30 % more CPU time
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                      "PLIANT_THREADS": "1", "PLIANT_BLAS_THREADS": "1"}


@dataclass
class Study:
    """A checked study: its tasks (each a dict of plain values, see :func:`run_task`) and the
    columns of its table."""

    path: str
    name: str
    job: str                      #: "s_curve", "lift" or "sequence"
    tasks: list                   #: [{"task", "scene", "job", "optimizer", "parameters"}]
    parameters: list              #: parameter names, in the file's order (the table's first columns)
    joint_names: list             #: the robot's joints (one column each, rad)
    sampling: str = "grid"        #: "grid" or "random"
    seed: int | None = None

    @property
    def varied(self) -> list:
        """The parameters that take more than one value across the tasks."""
        return [p for p in self.parameters if len({repr(t["parameters"][p]) for t in self.tasks}) > 1]

    @property
    def columns(self) -> list:
        return (["task"] + list(self.parameters) + list(RESULT_COLUMNS)
                + [f"{n}_rad" for n in self.joint_names] + ["message", "worker"])


# --- reading a study file ---------------------------------------------------------------------
def _scene_spec(path, node):
    """The study's ``scene`` as a sequence's scene value (see pliant.sequence.build_scene)."""
    v = _py(node)
    if v == "bar":
        return "yumi_bar"
    if v == "frame":
        return "yumi_frame"
    if isinstance(v, str) and v.lower().endswith((".yaml", ".yml")):
        from .scene_file import read_scene_file

        scene_file = _file(path, node, "scene")
        read_scene_file(scene_file)  # its mistakes are found now, with its own file and line
        return {"scene_file": str(Path(scene_file).resolve())}
    _err(path, node, f"scene must be bar, frame or a scene file (.yaml), got {v!r}")


def _joint_names(spec) -> list:
    if isinstance(spec, dict) and "scene_file" in spec:
        from .scene_file import read_scene_file

        return list(read_scene_file(spec["scene_file"]).robot.joint_names)
    if isinstance(spec, dict) and "urdf" in spec:
        from .robots import Robot

        return list(Robot.from_urdf(spec["urdf"], spec.get("collision_spheres")).joint_names)
    from . import robots

    return list(robots.yumi().joint_names)


def _is_float(name: str) -> bool:
    return name in FLOAT_PARAMETERS or region_parameter(name) is not None


def _region_names(spec) -> list:
    """The material regions of a scene spec's object ([] for one material)."""
    if isinstance(spec, dict) and "scene_file" in spec:
        from .scene_file import read_scene_file

        d = read_scene_file(spec["scene_file"])
        return list(d.mesh.region_names) if d.materials is not None else []
    return []


def _is_bar(spec) -> bool:
    return spec == "yumi_bar" or (isinstance(spec, dict) and "scene_file" not in spec)


def _check_value(path, node, name):
    """One parameter value (a scalar node), checked for its type; returned as plain data."""
    if _is_float(name):
        return _number(path, node, name)
    v = _py(node)
    if name in INT_PARAMETERS:
        if isinstance(v, bool) or not isinstance(v, int):
            _err(path, node, f"{name} must be a whole number, got {v!r}")
        return int(v)
    if name in FILE_PARAMETERS:
        return str(Path(_file(path, node, name)).resolve())
    from .control import METHODS

    if v not in METHODS:
        _err(path, node, f"method must be one of {', '.join(METHODS)}, got {v!r}")
    return v


def _values(path, node, name) -> list:
    """A grid entry: a list of values, or one value."""
    if isinstance(node, yaml.SequenceNode):
        if not node.value:
            _err(path, node, f"{name} is an empty list")
        return [_check_value(path, n, name) for n in node.value]
    if isinstance(node, yaml.MappingNode):
        _err(path, node, f"grid: {name} must be a value or a list of values (distributions are for random:)")
    return [_check_value(path, node, name)]


def _draw(path, node, name):
    """A random entry, as a function of the generator drawing its value."""
    if isinstance(node, yaml.SequenceNode):
        choices = _values(path, node, name)
        return lambda rng: choices[int(rng.integers(len(choices)))]
    if not isinstance(node, yaml.MappingNode):
        fixed = _check_value(path, node, name)
        return lambda rng: fixed
    items = _mapping(path, node, f"random: {name}")
    _check_keys(path, items, DISTRIBUTIONS, f"random: {name}")
    if len(items) != 1:
        _err(path, node, f"random: {name} needs one distribution: uniform or log_uniform")
    (kind, (knode, vnode)), = items.items()
    if not _is_float(name):
        _err(path, knode, f"random: {name} takes a list of values to choose from, not a {kind} distribution")
    if not isinstance(vnode, yaml.SequenceNode) or len(vnode.value) != 2:
        _err(path, vnode, f"random: {name}: {kind} needs [low, high]")
    lo, hi = (_number(path, n, f"random: {name}: {kind} bound") for n in vnode.value)
    if not lo < hi:
        _err(path, vnode, f"random: {name}: {kind} needs low < high, got [{lo:g}, {hi:g}]")
    if kind == "uniform":
        return lambda rng: float(rng.uniform(lo, hi))
    if lo <= 0:
        _err(path, vnode, f"random: {name}: log_uniform needs positive bounds, got [{lo:g}, {hi:g}]")
    return lambda rng: float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _parameter_items(path, node, what, reserved=()) -> dict:
    items = _mapping(path, node, what)
    for key, (knode, _) in items.items():
        if key not in PARAMETERS and key not in reserved and region_parameter(key) is None:
            _err(path, knode, f"unknown parameter {key!r} in {what} (parameters: {', '.join(PARAMETERS)})")
    return {k: v for k, v in items.items() if k not in reserved}


def load_study(path) -> Study:
    """Parse and check a study file (format in the module's docstring). @raises StudyError."""
    path = str(path)
    root, top = yaml_input.read_mapping(path, "a study file", "the study", StudyError)
    _check_keys(path, top, TOP_KEYS, "the study")
    name = str(_py(top["name"][1])) if "name" in top else Path(path).stem

    if "job" not in top:
        _err(path, root, "missing key 'job': {s_curve: AMPLITUDE}, {lift: HEIGHT} or {sequence: FILE}")
    job_items = _mapping(path, top["job"][1], "the job")
    _check_keys(path, job_items, JOB_KEYS, "the job")
    if len(job_items) != 1:
        _err(path, top["job"][1], f"the job needs exactly one of: {', '.join(sorted(JOB_KEYS))}")
    (job, (_, job_node)), = job_items.items()
    job_value = _check_value(path, job_node, job)

    if ("grid" in top) == ("random" in top):
        _err(path, root, "a study needs exactly one of 'grid' (every combination) or 'random' (a sample)")
    sampling = "grid" if "grid" in top else "random"
    where = f"{sampling}:"
    items = _parameter_items(path, top[sampling][1], sampling, reserved=("samples", "seed") if sampling == "random" else ())
    for key, (knode, _) in items.items():
        if key in JOB_KEYS and key != job:
            _err(path, knode, f"{where} {key} is the value of a {key} job; this study's job is {job}")

    if job == "sequence":
        if "scene" in top:
            _err(path, top["scene"][0], "a sequence names its scene: leave 'scene' out of a sequence study")
        from .sequence import load_sequence

        files = _values(path, items["sequence"][1], "sequence") if "sequence" in items else [job_value]
        specs = {f: load_sequence(f).scene for f in files}  # each sequence's mistakes are found now
    else:
        spec = _scene_spec(path, top["scene"][1]) if "scene" in top else "yumi_bar"
        specs = {None: spec}
    joint_names = _joint_names(next(iter(specs.values())))
    for f, spec in specs.items():
        if _joint_names(spec) != joint_names:
            _err(path, items["sequence"][1], f"the sequences' robots differ ({f} has other joints): one study, one robot")
    for key, (knode, _) in items.items():
        per_region = region_parameter(key)
        if per_region is None:
            continue
        for spec in specs.values():
            regions = _region_names(spec)
            if per_region[1] not in regions:
                _err(path, knode, f"unknown parameter {key!r} in {sampling}: "
                                  + (f"the object's material regions are {', '.join(regions)}" if regions else
                                     "the object has one material (per-region parameters need a scene file with "
                                     "regions:)"))
    mesh_keys = [k for k in MESH_PARAMETERS if k in items]
    if len(mesh_keys) == 2:
        _err(path, items["mesh"][0], "cells_across and mesh both give the bar's mesh: use one")
    for key in mesh_keys:
        if not all(_is_bar(s) for s in specs.values()):
            _err(path, items[key][0], f"{where} {key} replaces the bar of a bar scene; this study's scene "
                                      "names its own object")
    if job == "s_curve" and "yumi_frame" in specs.values():
        _err(path, job_node, "an s_curve job bends a bar along its centre-line; the frame takes a lift job")

    optimizer = {"method": "gauss_newton"}
    if "optimizer" in top:
        opt_items = _mapping(path, top["optimizer"][1], "the optimizer")
        _check_keys(path, opt_items, set(FLOAT_OPTIONS + INT_OPTIONS + ("method",)), "the optimizer")
        optimizer.update({k: _check_value(path, v, k) for k, (_, v) in opt_items.items()})

    if sampling == "grid":
        grid = {k: _values(path, v, k) for k, (_, v) in items.items()}
        count = math.prod(len(v) for v in grid.values())
        if count > MAX_TASKS:
            _err(path, top["grid"][0], f"the grid makes {count:,} tasks; a study holds at most {MAX_TASKS:,}")
        points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())]
        seed = None
    else:
        rnd = _mapping(path, top["random"][1], "random")
        for key in ("samples", "seed"):
            if key not in rnd:
                _err(path, top["random"][1], f"random needs {key}: "
                                             + ("how many tasks" if key == "samples" else "a whole number (the same seed draws the same tasks)"))
        samples, seed = (_py(rnd[k][1]) for k in ("samples", "seed"))
        if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= MAX_TASKS:
            _err(path, rnd["samples"][1], f"random: samples must be a whole number in [1, {MAX_TASKS:,}], got {samples!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            _err(path, rnd["seed"][1], f"random: seed must be a whole number >= 0, got {seed!r}")
        draws = {k: _draw(path, v, k) for k, (_, v) in items.items()}
        rng = np.random.default_rng(seed)
        points = [{k: d(rng) for k, d in draws.items()} for _ in range(samples)]

    tasks = []
    for i, p in enumerate(points):
        seq_file = p.get("sequence", job_value if job == "sequence" else None)
        scene = specs[seq_file] if job == "sequence" else specs[None]
        tasks.append({"task": i, "scene": scene, "job": {job: p.get(job, job_value)},
                      "optimizer": dict(optimizer), "parameters": p})
    return Study(path, name, job, tasks, list(items), joint_names, sampling, seed)


# --- one task -----------------------------------------------------------------------------------
def _task_scene(task):
    from .mesh import load_mesh
    from .sequence import build_scene
    from .statics import Material

    p = task["parameters"]
    material = None
    if any(k in MATERIAL_PARAMETERS or region_parameter(k) for k in p):
        # the values a task does not set are the scene's own, region by region
        base, regions = [Material()], [None]
        spec = task["scene"]
        if isinstance(spec, dict) and "scene_file" in spec:
            from .scene_file import read_scene_file

            d = read_scene_file(spec["scene_file"])
            if d.materials is not None:
                base, regions = list(d.materials), list(d.mesh.region_names)
            else:
                base = [d.material]
        materials = [Material(**{k: p.get(f"{k}_{r}", p.get(k, getattr(m, k))) if r else p.get(k, getattr(m, k))
                                 for k in MATERIAL_PARAMETERS})
                     for m, r in zip(base, regions)]
        material = materials if len(materials) > 1 else materials[0]
    mesh = None
    if "cells_across" in p:
        from .mesh import make_bar

        mesh = make_bar(p["cells_across"])
    elif "mesh" in p:
        mesh = load_mesh(p["mesh"])
    return build_scene(task["scene"], material=material, mesh=mesh)


def _optimize(scene, terms, options, totals):
    """One minimize from where the scene is; its counts added to ``totals``."""
    from . import control

    opts = dict(options)
    method = opts.pop("method")
    r = control.minimize(scene, scene.objective(*terms), method=method, **opts)
    if not np.array_equal(scene.theta, r.theta):
        scene.solve(r.theta)  # the next step starts where this one ended
    totals["iterations"] += r.iterations
    totals["statics_solves"] += r.statics_solves
    return r


def _settle_sequence(scene, path, options, totals):
    """Each step of the sequence applied, then settled by the optimizer (see the module's docstring)."""
    from .scenes import s_curve
    from .sequence import load_sequence, resolve_targets

    seq = load_sequence(path)
    centre = scene.centerline_target() if any(s.centerline is not None for s in seq.steps) else None
    targets, curve, r = {}, None, None
    for step, resolved in zip(seq.steps, resolve_targets(seq, scene.mesh)):
        x = scene.positions
        if step.clear:
            targets.clear()
            curve = None
        for node, target, offset in resolved:  # a ramp's end point: the path to it is not simulated
            targets[node] = target if target is not None else x[node] + offset
        if step.centerline is not None:
            curve = s_curve(centre, amplitude=step.centerline[1]) if isinstance(step.centerline, tuple) else step.centerline
        if not targets and curve is None:
            continue
        terms = []
        if targets:
            terms.append(scene.node_targets(list(targets), np.array(list(targets.values()))))
        if curve is not None:
            centre.set_curve(curve)
            terms.append(centre)
        r = _optimize(scene, terms, options, totals)
    if r is None:
        raise ValueError(f"{path}: the sequence sets no target")
    return r


def _run_job(task, totals):
    from .scenes import s_curve

    scene = _task_scene(task)
    options = {**task["optimizer"], **{k: v for k, v in task["parameters"].items()
                                       if k in FLOAT_OPTIONS + INT_OPTIONS + ("method",)}}
    (job, value), = task["job"].items()
    if job == "sequence":
        return scene, _settle_sequence(scene, value, options, totals)
    if job == "s_curve":
        centre = scene.centerline_target()
        centre.set_curve(s_curve(centre, amplitude=value))
        return scene, _optimize(scene, [centre], options, totals)
    node = scene.nearest_node(scene.positions.mean(axis=0))
    target = scene.positions[node] + [0.0, 0.0, value]
    return scene, _optimize(scene, [scene.node_targets([node], [target])], options, totals)


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


def _pliant_version() -> str:
    from . import __version__

    return __version__


def run_task(task: dict) -> dict:
    """Run one task of a study (``Study.tasks``) and return its row: the task's index and
    parameters, ``status`` (the optimizer's status in lower case, or ``error``), the final mean
    error (mm), iterations and statics solves, wall and CPU seconds, the final joint angles
    (rad) and ``message``: the optimizer's when it did not converge, the exception's type and
    message for a task that failed. Never raises for a failure of the task itself."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    row = {"task": task["task"], **task["parameters"]}
    totals = {"iterations": 0, "statics_solves": 0}
    try:
        scene, r = _run_job(task, totals)
        row.update(status=r.status.name.lower(), final_error_mm=float(r.mean_error_mm), **totals,
                   message="" if r.status.name == "CONVERGED" else r.message)
        row.update({f"{n}_rad": float(v) for n, v in zip(scene.robot.joint_names, r.theta)})
    except Exception as e:  # any failure of this task is its row's to report; the study goes on
        row.update(status="error", final_error_mm=math.nan, **totals, message=f"{type(e).__name__}: {e}")
    row.update(wall_s=time.perf_counter() - wall0, cpu_s=time.process_time() - cpu0, worker=_worker_address())
    return row


def _lost_task_row(study: Study, task: dict, why: str) -> dict:
    """The row of a task Dask could not run (its workers kept dying, it was cancelled)."""
    row = {c: math.nan for c in study.columns}
    row.update(task=task["task"], **task["parameters"], status="error", message=why, worker="", iterations=0,
               statics_solves=0)
    return row


# --- the table ----------------------------------------------------------------------------------
def _cell(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return repr(v) if isinstance(v, float) else str(v)


class _RowWriter:
    """PREFIX.csv, a row appended (and flushed) as each task ends, so an interrupted study keeps
    what it computed; rewritten in task order at the end."""

    def __init__(self, path: Path, columns: list):
        self.path, self.columns = path, columns
        self._file = open(path, "w", newline="")
        self._csv = csv.writer(self._file)
        self._csv.writerow(columns)
        self._file.flush()

    def write(self, row: dict) -> None:
        self._csv.writerow([_cell(row.get(c)) for c in self.columns])
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def write_table(rows: list, columns: list, prefix) -> dict:
    """PREFIX.csv and PREFIX.parquet of the rows (in the order given); {"csv": path, "parquet": path}."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    prefix = Path(prefix)
    paths = {"csv": prefix.with_name(prefix.name + ".csv"), "parquet": prefix.with_name(prefix.name + ".parquet")}
    with open(paths["csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])
    data = {c: [r.get(c) for r in rows] for c in columns}
    # a value a failed task has not (NaN, None) is a null, as in the CSV's empty cell
    table = pa.table({c: pa.array(v, from_pandas=True) for c, v in data.items()})
    pq.write_table(table, paths["parquet"])
    return paths


@dataclass
class StudyResult:
    """The rows of a study, in task order (each a dict keyed by ``Study.columns``)."""

    study: Study
    rows: list
    wall_s: float                 #: seconds from the first submission to the last row (cluster start aside)
    complete: bool = True         #: False for a study interrupted before every row came back
    files: dict = field(default_factory=dict)  #: {"csv", "parquet", "png"}: what was written

    def column(self, name: str) -> np.ndarray:
        return np.array([r.get(name) for r in self.rows])

    @property
    def failed(self) -> list:
        return [r for r in self.rows if r["status"] == "error"]

    @property
    def scenes_per_second(self) -> float:
        return len(self.rows) / self.wall_s if self.wall_s > 0 else math.nan

    def table(self):
        """The rows as a pyarrow Table (``.to_pandas()`` with pandas installed)."""
        import pyarrow as pa

        return pa.table({c: pa.array([r.get(c) for r in self.rows], from_pandas=True) for c in self.study.columns})


class StudyInterrupted(KeyboardInterrupt):
    """Ctrl-C during a study: the tasks not finished were cancelled; ``result`` holds the rows
    that had come back (also written, when the study writes files)."""

    def __init__(self, result: StudyResult):
        super().__init__(f"interrupted with {len(result.rows)} of {len(result.study.tasks)} rows")
        self.result = result


def _require(*modules) -> None:
    """Fail before any task runs when a package the study needs is missing."""
    import importlib.util

    missing = [m for m in modules if m and importlib.util.find_spec(m) is None]
    if missing:
        raise RuntimeError(f"a study needs {', '.join(missing)}: pip install 'dask[distributed]' pyarrow "
                           "(or pliant[sweep])")


# --- running a study ------------------------------------------------------------------------------
@contextmanager
def local_client(workers: int):
    """A Client of a new LocalCluster of ``workers`` processes of one thread each, with
    :data:`WORKER_ENVIRONMENT` and Ctrl-C left to this process (:func:`dask_setup`); closed,
    workers and all, on leaving."""
    import logging
    import os

    import dask
    from distributed import Client, LocalCluster

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    # the nanny sets its pre-spawn environment in this process before it starts (and restarts) a
    # worker, since glibc and the thread pools read it as a process starts; it is undone here after
    keys = set(WORKER_ENVIRONMENT) | {"PYTHONHASHSEED", "MALLOC_TRIM_THRESHOLD_"}
    saved = {k: os.environ.get(k) for k in keys}
    try:
        # no dashboard: a study needs no web server, and two studies at once would fight for its port
        with dask.config.set({"distributed.nanny.pre-spawn-environ": WORKER_ENVIRONMENT}), \
                LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                             preload=["pliant.sweep"], silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            client.wait_for_workers(workers, timeout=120)
            yield client
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def _client(workers: int, scheduler: str | None, client):
    """The Client given, one of the cluster at ``scheduler``, or one of a new LocalCluster."""
    if client is not None:
        yield client
    elif scheduler is not None:
        from distributed import Client

        try:
            c = Client(scheduler)  # waits distributed.comm.timeouts.connect (30 s by default)
        except OSError as e:  # a timeout is one: not to be taken for a failed write of the table
            raise RuntimeError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
        with c:
            c.wait_for_workers(1, timeout=60)
            _check_workers(c)
            yield c
    else:
        with local_client(workers) as c:
            yield c


def dask_setup(worker) -> None:
    """Run in each worker process of the study's LocalCluster as it starts (its preload): a
    terminal's Ctrl-C reaches every process of the group, and the study's own process cancels
    the tasks and closes the cluster, so the workers ignore it instead of each dying with a
    traceback of its own."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _check_workers(client) -> None:
    """The workers of an existing cluster run this pliant (the tasks call it by name)."""
    from . import __version__

    try:
        versions = client.run(_pliant_version)
    except Exception as e:
        raise RuntimeError(f"the cluster's workers cannot run pliant ({type(e).__name__}: {e}); install it there") from None
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        raise RuntimeError(f"workers run another pliant than this one ({__version__}): {other}")


def _task_key(study: Study, task: dict) -> str:
    from dask.base import tokenize

    return f"pliant-sweep-{task['task']}-{tokenize(task)}"


def run_study(study: Study | str, out=None, workers: int = 2, scheduler: str | None = None, client=None,
              progress=None, plot: bool = True) -> StudyResult:
    """Run every task of a study on dask.distributed and gather the rows in task order.

    ``workers``: the size of the LocalCluster made for the study (one thread each; see
    :data:`WORKER_ENVIRONMENT`); 0 runs the tasks one after another in this process, without
    Dask. ``scheduler``: the address of a running cluster (``tcp://HOST:PORT``) to use instead,
    whose workers have the same pliant installed and see the study's files at the same paths
    (start them with ``--nthreads 1``). ``client``: a dask Client to use as it is.
    ``out``: a path prefix; PREFIX.csv grows a row as each task ends, and at the end holds the
    table in task order, with PREFIX.parquet and the summary plot PREFIX.png.
    ``progress(row, done, total)`` is called as each row arrives.

    A task that fails has its error in its row. Ctrl-C cancels the tasks still to run, writes
    the rows that came back and raises :class:`StudyInterrupted` (a KeyboardInterrupt)."""
    if not isinstance(study, Study):
        study = load_study(study)
    _require("distributed" if workers or scheduler or client else None, "pyarrow" if out is not None else None)
    total = len(study.tasks)
    out = Path(out) if out is not None else None
    writer = []  # PREFIX.csv, opened with the first row: a study that ran nothing leaves no file
    rows: dict = {}
    t0 = [time.perf_counter()]  # reset once the cluster is up: its start is not the study's time
    t_last = [t0[0]]

    def arrived(row):
        rows[row["task"]] = row
        t_last[0] = time.perf_counter()
        if out is not None:
            if not writer:
                writer.append(_RowWriter(out.with_name(out.name + ".csv"), study.columns))
            writer[0].write(row)
        if progress is not None:
            progress(row, len(rows), total)

    interrupted = False
    try:
        if workers == 0 and scheduler is None and client is None:
            for task in study.tasks:
                arrived(run_task(task))
        else:
            with _client(workers, scheduler, client) as c:
                t0[0] = time.perf_counter()
                _gather(c, study, arrived)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for w in writer:
            w.close()
    result = StudyResult(study, [rows[i] for i in sorted(rows)], t_last[0] - t0[0], not interrupted)
    if out is not None and result.rows:
        result.files = write_table(result.rows, study.columns, out)
        if plot:
            result.files["png"] = out.with_name(out.name + ".png")
            fig = plot_summary(result)
            fig.savefig(result.files["png"], dpi=110)
            import matplotlib.pyplot as plt

            plt.close(fig)
    if interrupted:
        raise StudyInterrupted(result)
    return result


def _gather(client, study: Study, arrived) -> None:
    """Submit every task and hand each row to ``arrived`` as it comes back; on any exception
    (Ctrl-C) the tasks not done are cancelled before it propagates."""
    from distributed import as_completed

    # pure: a task's key is a function of its dict, so a rerun after a lost worker is the same task
    futures = [client.submit(run_task, t, key=_task_key(study, t), pure=True) for t in study.tasks]
    task_of = {f.key: t for f, t in zip(futures, study.tasks)}
    try:
        for f in as_completed(futures):
            task = task_of[f.key]
            if f.status == "finished":
                arrived(f.result())
            else:  # KilledWorker (its workers kept dying), cancelled: the row says which
                try:
                    why = f.exception()
                    why = f"{type(why).__name__}: {why}"
                except Exception as e:
                    why = f"{type(e).__name__}: {e}"
                arrived(_lost_task_row(study, task, why))
            f.release()
    except BaseException:
        client.cancel(futures)
        raise


# --- the summary plot -------------------------------------------------------------------------------
def _x_parameter(result: StudyResult):
    numeric = [p for p in result.study.varied if _is_float(p) or p in INT_PARAMETERS]
    if "youngs_modulus" in numeric:
        return "youngs_modulus"
    return numeric[0] if numeric else None


def plot_summary(result: StudyResult, x: str | None = None, joint: str | None = None):
    """A figure of two axes over the tasks that ran: the final error (mm) and one joint angle
    (deg; default the joint that varies most) against parameter ``x`` (default Young's modulus
    if it varies, else the first numeric parameter that does, else the task index)."""
    import matplotlib.pyplot as plt

    x = _x_parameter(result) if x is None else x
    ok = [r for r in result.rows if r["status"] != "error"]
    xs = np.array([r[x] if x else r["task"] for r in ok], dtype=float)
    names = result.study.joint_names
    angles = np.array([[r[f"{n}_rad"] for n in names] for r in ok]).reshape(len(ok), len(names))
    if joint is None:
        joint = names[int(np.argmax(np.ptp(angles, axis=0)))] if len(ok) else names[0]
    fig, (ax_error, ax_joint) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax_error.scatter(xs, [r["final_error_mm"] for r in ok], s=18)
    ax_error.set_ylabel("final mean error (mm)")
    ax_joint.scatter(xs, np.degrees(angles[:, names.index(joint)]), s=18, color="tab:orange")
    ax_joint.set_ylabel(f"{joint} (deg)")
    label = {"youngs_modulus": "Young's modulus E (Pa)", "poisson_ratio": "Poisson's ratio",
             "density": "density (kg/m^3)"}.get(x, x or "task")
    failed = len(result.rows) - len(ok)
    for ax in (ax_error, ax_joint):
        ax.set_xlabel(label)
        ax.grid(True, alpha=0.3)
    ax_error.set_title(f"{result.study.name}: {len(ok)} tasks" + (f" ({failed} failed, not shown)" if failed else ""))
    fig.tight_layout()
    return fig
