"""Calibration: fit a scene's model parameters to measured marker positions.

The shapes pliant predicts depend on material values nobody measured well (a foam's E, nu and rho
are rarely known to better than 20-50 %) and on where exactly the grippers hold the object. Given
measured 3D points on the object (markers) at known joint configurations, :func:`calibrate` fits
the chosen parameters by Levenberg-Marquardt on the parameter sensitivity dx/dp = H^-1 dF/dp (one
back-substitution per parameter with the factorization statics holds, see
``ShapeScene.parameter_sensitivity``), within bounds, and reports the residual of every
observation, the parameters' standard deviations from the Gauss-Newton covariance (the noise
variance estimated from the residuals) and which parameters the data cannot tell apart.

What shapes can and cannot tell: with grips much stiffer than the object, the equilibrium
depends on E and rho only through rho / E (elastic forces scale with E, weight with rho), at any
number of poses. Fitting both warns that they are not identifiable; weigh the object for rho and
fit E (and nu, and the grip offsets).

Observation files (CSV, SI units: metres, radians; ``#`` starts a comment line), one marker
measurement per row::

    pose,marker,x,y,z,tet,b0,b1,b2,b3,rest_x,rest_y,rest_z,<one column per joint>
    lifted,m01,0.41,0.12,0.38,,,,,,0.40,0.12,0.39,...

- ``pose``: the name of a joint configuration; its joint columns (the robot's joint names, in
  radians) must be equal on all of its rows.
- ``marker``: the marker's name; ``x, y, z``: its measured position in the robot's base frame.
- where the marker sits on the object, either ``tet, b0..b3`` (an element of the rest mesh and
  barycentric coordinates in it, summing to 1) or ``rest_x, rest_y, rest_z`` (a rest position:
  the marker is the nearest point of the rest mesh's surface). A marker keeps its place across
  poses. Columns of the form not used may be left out of the header or left empty.

Malformed rows raise :class:`ObservationFileError` naming the file, the line and the column.
"""

from __future__ import annotations

import csv
import math
import threading
import time
import types
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .control import SceneParameters
from .mesh import nearest_surface_point
from .scene_file import scene_document
from .statics import MATERIAL_PARAMETERS, region_parameter

__all__ = ["MarkerBinding", "PoseObservations", "Observations", "ObservationFileError", "CalibrationResult",
           "CalibrationWarning", "calibrate", "read_observations", "write_observations", "synthetic_observations",
           "surface_markers", "example_poses", "example_truth", "write_example_observations", "parameter_selection", "write_fitted_scene", "fitted_scene_document", "DEFAULT_BOUNDS",
           "ClosedLoop"]

#: Default bounds of each kind of parameter (SI). Poisson's ratio stays below 0.49: the
#: compressible neo-Hookean material locks up towards 0.5.
DEFAULT_BOUNDS = {
    "youngs_modulus": (1.0, 1e10),
    "poisson_ratio": (0.0, 0.49),
    "density": (1e-2, 2e4),
    "grip_stiffness": (1e-3, 1e12),
    "grip_offset": (-0.05, 0.05),
}
#: Short names accepted for the parameters (``--fit E,nu,rho``; ``E_insert`` for the region
#: ``insert`` of an object of several materials).
ALIASES = {"E": "youngs_modulus", "nu": "poisson_ratio", "rho": "density", "K": "grip_stiffness"}


def _full_name(raw: str) -> str:
    """A parameter's name from a name or alias: E -> youngs_modulus, E_insert -> youngs_modulus_insert."""
    if raw in ALIASES:
        return ALIASES[raw]
    short, _, region = raw.partition("_")
    if region and short in ("E", "nu", "rho"):
        return f"{ALIASES[short]}_{region}"
    return raw
#: Offsets are fitted in millimetres, the positive parameters by their logarithm: steps of
#: comparable size in every direction, whatever the units.
OFFSET_SCALE = 1e-3
#: A direction of the (column-normalised) Jacobian whose singular value is below this fraction
#: of the largest is one the data cannot resolve: its parameters are reported unidentifiable.
#: Their standard deviations are then inflated about 30-fold or more by their correlation
#: (against fitting each alone), so a value is only as good as the others are known.
IDENTIFIABILITY_THRESHOLD = 0.03


#: The fit has converged when a step changes no fitted coordinate by more than this (a relative
#: 1e-9 of E, rho or K, 1e-9 of nu, 1e-9 mm of an offset) ...
STEP_TOLERANCE = 1e-9
#: ... or when this many damped steps in a row fail to decrease the misfit.
MAX_REJECTED_STEPS = 12


class ObservationFileError(ValueError):
    """A malformed observation file: the message names the file, the line and the column."""


class CalibrationWarning(UserWarning):
    """The data cannot determine some of the fitted parameters (they are named)."""


@dataclass
class MarkerBinding:
    """Where a marker sits on the object: a fixed weighted average of rest-mesh nodes."""

    nodes: np.ndarray    #: (k,) node indices
    weights: np.ndarray  #: (k,) weights summing to 1

    def position(self, x: np.ndarray) -> np.ndarray:
        """The marker's position (3,) for node positions x (n, 3)."""
        return self.weights @ x[self.nodes]

    def same_as(self, other: "MarkerBinding") -> bool:
        return (len(self.nodes) == len(other.nodes) and np.array_equal(self.nodes, other.nodes)
                and np.allclose(self.weights, other.weights, rtol=0, atol=1e-12))


def tet_binding(mesh, tet: int, barycentric) -> MarkerBinding:
    """A marker inside element ``tet`` of the rest mesh at barycentric coordinates (4, sum 1)."""
    b = np.asarray(barycentric, dtype=np.float64).reshape(-1)
    if not 0 <= tet < mesh.num_tets:
        raise ValueError(f"tet {tet} is outside the mesh's {mesh.num_tets} elements")
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise ValueError(f"barycentric coordinates must be 4 finite numbers, got {barycentric!r}")
    if abs(b.sum() - 1.0) > 1e-6 or np.any(b < -1e-9):
        raise ValueError(f"barycentric coordinates must be >= 0 and sum to 1, got {b.tolist()} (sum {b.sum():.9g})")
    return MarkerBinding(np.asarray(mesh.tets[tet], dtype=np.int64), b)


def surface_binding(mesh, rest_point) -> MarkerBinding:
    """A marker at the rest-mesh surface point nearest to ``rest_point`` (m)."""
    nodes, weights = nearest_surface_point(mesh, rest_point)
    return MarkerBinding(nodes, weights)


def surface_markers(mesh, count: int, seed: int = 0) -> list[MarkerBinding]:
    """``count`` markers spread over the rest surface (distinct boundary triangles, random points
    in them): markers for synthetic studies."""
    faces = np.asarray(mesh.boundary_faces(), dtype=np.int64)
    if not 0 < count <= len(faces):
        raise ValueError(f"count must be in [1, {len(faces)}] (the surface's triangles), got {count}")
    rng = np.random.default_rng(seed)
    out = []
    for f in rng.choice(len(faces), size=count, replace=False):
        w = rng.dirichlet(np.ones(3))
        out.append(MarkerBinding(faces[f].copy(), w))
    return out


@dataclass
class PoseObservations:
    """The markers measured at one joint configuration."""

    name: str
    theta: np.ndarray                 #: (nq,) rad
    markers: list                     #: marker names
    bindings: list                    #: MarkerBinding per marker
    measured: np.ndarray              #: (k, 3) m, robot base frame
    lines: list = field(default_factory=list)  #: the file line of each marker (for reports)
    #: (n, 3) m: the equilibrium the object was on when observed (e.g. a controller's published
    #: x), which the fit's pose starts from, so it follows that branch; None: solved from the
    #: reference configuration
    start_x: np.ndarray | None = None


@dataclass
class Observations:
    poses: list                       #: PoseObservations
    source: str = ""                  #: the file read, if any

    @property
    def count(self) -> int:
        """Number of marker measurements."""
        return sum(len(p.markers) for p in self.poses)


# --- the observation file -----------------------------------------------------------------------

BASE_COLUMNS = ("pose", "marker", "x", "y", "z")
TET_COLUMNS = ("tet", "b0", "b1", "b2", "b3")
REST_COLUMNS = ("rest_x", "rest_y", "rest_z")


def read_observations(path, scene) -> Observations:
    """Read an observation CSV (format in the module's docstring) for ``scene`` (a
    :class:`pliant.scenes.Scene`: its robot's joint names, its rest mesh). Raises
    :class:`ObservationFileError` naming the file, line and column."""
    path = str(path)
    if Path(path).is_dir():
        raise ObservationFileError(f"{path}: is a directory, not an observation file")
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ObservationFileError(f"{path}: not UTF-8 text (byte {e.start})") from None
    joints = list(scene.robot.joint_names)
    lo, hi = scene.robot.lower_limits, scene.robot.upper_limits
    mesh = scene.mesh
    header, header_line = None, 0
    poses: dict[str, PoseObservations] = {}
    marker_at: dict[str, tuple[MarkerBinding, int]] = {}
    for line_no, row in _rows(text):
        def fail(msg, column=None):
            where = f" column {column!r}:" if column else ""
            raise ObservationFileError(f"{path}:{line_no}:{where} {msg}")

        if header is None:
            header, header_line = [c.strip() for c in row], line_no
            known = set(BASE_COLUMNS) | set(TET_COLUMNS) | set(REST_COLUMNS) | set(joints)
            unknown = [c for c in header if c not in known]
            if unknown:
                fail(f"unknown column(s) {', '.join(map(repr, unknown))}; expected {', '.join(BASE_COLUMNS)}, "
                     f"tet and b0..b3 or rest_x..rest_z, and the joints {', '.join(joints)}")
            dup = sorted({c for c in header if header.count(c) > 1})
            if dup:
                fail(f"column(s) {', '.join(map(repr, dup))} appear more than once")
            missing = [c for c in (*BASE_COLUMNS, *joints) if c not in header]
            if missing:
                fail(f"missing column(s) {', '.join(map(repr, missing))}")
            has_tet = any(c in header for c in TET_COLUMNS)
            has_rest = any(c in header for c in REST_COLUMNS)
            for group, present in ((TET_COLUMNS, has_tet), (REST_COLUMNS, has_rest)):
                if present and not all(c in header for c in group):
                    fail(f"columns {', '.join(group)} go together; missing "
                         f"{', '.join(c for c in group if c not in header)}")
            if not (has_tet or has_rest):
                fail("no marker placement columns: give tet, b0, b1, b2, b3 or rest_x, rest_y, rest_z")
            continue
        if len(row) != len(header):
            fail(f"{len(row)} fields, the header (line {header_line}) has {len(header)}")
        cells = {c: v.strip() for c, v in zip(header, row)}

        def number(column):
            v = cells.get(column, "")
            if v == "":
                fail("is empty; expected a number", column)
            try:
                value = float(v)
            except ValueError:
                fail(f"expected a number, got {v!r}", column)
            if not math.isfinite(value):
                fail(f"is {v}: observations must be finite numbers", column)
            return value

        pose_name, marker = cells["pose"], cells["marker"]
        if not pose_name:
            fail("is empty; name the pose", "pose")
        if not marker:
            fail("is empty; name the marker", "marker")
        measured = np.array([number(c) for c in ("x", "y", "z")])
        theta = np.array([number(j) for j in joints])
        for k, j in enumerate(joints):
            if not lo[k] - 1e-9 <= theta[k] <= hi[k] + 1e-9:
                fail(f"{theta[k]:.6g} rad is outside the joint's limits [{lo[k]:.6g}, {hi[k]:.6g}]", j)
        tet_given = any(cells.get(c, "") != "" for c in TET_COLUMNS)
        rest_given = any(cells.get(c, "") != "" for c in REST_COLUMNS)
        if tet_given == rest_given:
            fail("give the marker's place either by tet, b0..b3 or by rest_x, rest_y, rest_z "
                 f"({'both' if tet_given else 'neither'} given)")
        if tet_given:
            t = cells.get("tet", "")
            try:
                tet = int(t)
            except ValueError:
                fail(f"expected an element index, got {t!r}", "tet")
            if not 0 <= tet < mesh.num_tets:
                fail(f"element {tet} is outside the mesh's {mesh.num_tets} elements", "tet")
            try:
                binding = tet_binding(mesh, tet, [number(c) for c in TET_COLUMNS[1:]])
            except ValueError as e:
                fail(str(e), "b0")
        else:
            binding = surface_binding(mesh, [number(c) for c in REST_COLUMNS])
        if marker in marker_at and not marker_at[marker][0].same_as(binding):
            fail(f"marker {marker!r} is placed differently on line {marker_at[marker][1]}; a marker keeps its "
                 "place on the object across poses", "marker")
        marker_at.setdefault(marker, (binding, line_no))
        pose = poses.get(pose_name)
        if pose is None:
            pose = poses[pose_name] = PoseObservations(pose_name, theta, [], [], np.zeros((0, 3)), [])
        else:
            k = int(np.argmax(theta != pose.theta)) if np.any(theta != pose.theta) else -1
            if k >= 0:
                fail(f"pose {pose_name!r} has {float(pose.theta[k])!r} rad on line {pose.lines[0]}, here {float(theta[k])!r}: "
                     "the joints of a pose are the same on all its rows", joints[k])
        if marker in pose.markers:
            fail(f"marker {marker!r} is measured twice in pose {pose_name!r} (line "
                 f"{pose.lines[pose.markers.index(marker)]})", "marker")
        pose.markers.append(marker)
        pose.bindings.append(binding)
        pose.measured = np.vstack([pose.measured, measured])
        pose.lines.append(line_no)
    if header is None:
        raise ObservationFileError(f"{path}:1: empty observation file (no header)")
    if not poses:
        raise ObservationFileError(f"{path}:{header_line}: no observations after the header")
    return Observations(list(poses.values()), path)


def _rows(text: str):
    """(line number, fields) of the CSV rows, comment (#) and blank lines skipped."""
    lines = text.splitlines()
    for k, line in enumerate(lines, start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        yield k, next(csv.reader([line]))


def write_observations(path, observations: Observations, scene, rest_points: list | None = None,
                       comment: str = "") -> None:
    """Write observations as CSV (tet and barycentric placement: each marker's nodes must be a
    tet's corners or a boundary triangle of one). ``comment`` lines go on top as # comments."""
    mesh = scene.mesh
    tets = np.sort(np.asarray(mesh.tets), axis=1)
    joints = list(scene.robot.joint_names)
    with open(path, "w", newline="") as f:
        for c in comment.splitlines():
            f.write(f"# {c}\n")
        w = csv.writer(f)
        w.writerow([*BASE_COLUMNS, *TET_COLUMNS, *joints])
        for pose in observations.poses:
            for name, b, p in zip(pose.markers, pose.bindings, pose.measured):
                tet, bary = _as_tet_coordinates(tets, np.asarray(mesh.tets), b)
                w.writerow([pose.name, name, *(f"{v:.9f}" for v in p), tet, *(f"{v:.12f}" for v in bary),
                            *(repr(float(t)) for t in pose.theta)])


def _as_tet_coordinates(sorted_tets, tets, binding: MarkerBinding):
    """An element holding all of a binding's nodes, and the binding's weights as its 4 coordinates."""
    need = set(int(n) for n in binding.nodes)
    for e in np.flatnonzero(np.isin(sorted_tets, list(need)).sum(axis=1) == len(need)):
        bary = np.zeros(4)
        for n, w in zip(binding.nodes, binding.weights):
            bary[list(tets[e]).index(int(n))] += w
        return int(e), bary
    raise ValueError(f"no element holds all of the marker's nodes {sorted(need)}")


def synthetic_observations(scene, thetas, markers: list[MarkerBinding], truth: SceneParameters | None = None,
                           noise: float = 0.0,
                           seed: int = 0, pose_names=None) -> Observations:
    """What markers would measure on the object pliant predicts with the parameters ``truth`` (a
    SceneParameters; default the scene's own) at each configuration of ``thetas``, plus Gaussian
    noise of standard deviation ``noise`` (m) per coordinate (a fixed ``seed``). The "real"
    object of synthetic studies; ``scene`` itself is left as it was."""
    rng = np.random.default_rng(seed)
    names = pose_names or [f"pose{k}" for k in range(len(thetas))]
    poses = []
    for name, theta in zip(names, thetas):
        core = _pose_scene(scene.core, truth if truth is not None else scene.core.parameters, theta, name)
        x = core.positions
        p = np.array([b.position(x) for b in markers]) + noise * rng.standard_normal((len(markers), 3))
        poses.append(PoseObservations(name, np.array(theta, dtype=np.float64), [f"m{k:02d}" for k in range(len(markers))],
                                      list(markers), p))
    return Observations(poses)


def example_poses(scene) -> list:
    """Three YuMi configurations for calibration studies: theta0, both elbows (joint 4) bent by
    0.15 rad (the object swings about 2 cm), and the wrists (joint 5) bent by +-0.15 rad (it
    bends by about 2 cm)."""
    names = list(scene.robot.joint_names)
    for j in ("yumi_joint_4_l", "yumi_joint_4_r", "yumi_joint_5_l", "yumi_joint_5_r"):
        if j not in names:
            raise ValueError(f"example_poses: the robot has no joint {j!r} (these poses are the YuMi's)")
    theta0 = np.asarray(scene.theta0, dtype=np.float64)
    elbows, wrists = theta0.copy(), theta0.copy()
    elbows[[names.index("yumi_joint_4_l"), names.index("yumi_joint_4_r")]] += 0.15
    wrists[names.index("yumi_joint_5_l")] += 0.15
    wrists[names.index("yumi_joint_5_r")] -= 0.15
    return [theta0, elbows, wrists]


#: The hidden truth of the shipped example (meshes/observations/bar_three_poses.csv): the
#: default bar softer than assumed (E 42 kPa instead of 50), nu 0.36 instead of 0.3, held 2 mm
#: off along the left gripper's y and -1 mm along its z; rho as assumed (the bar was weighed).
EXAMPLE_TRUTH = {"youngs_modulus": 42e3, "poisson_ratio": 0.36, "grip_offset_left": (0.0, 0.002, -0.001)}
EXAMPLE_NOISE = 1e-3  #: m per coordinate, seed 0


def example_truth(scene):
    """The example's true SceneParameters on ``scene`` (its other parameters kept)."""
    truth = scene.core.parameters
    truth.material.youngs_modulus = EXAMPLE_TRUTH["youngs_modulus"]
    truth.material.poisson_ratio = EXAMPLE_TRUTH["poisson_ratio"]
    offsets = [np.zeros(3) for _ in truth.grip_offsets]
    offsets[list(scene.core.grip_names()).index("left")] = np.array(EXAMPLE_TRUTH["grip_offset_left"])
    truth.grip_offsets = offsets
    return truth


def write_example_observations(path) -> Observations:
    """Write the shipped example: 20 markers on the default bar at the three
    :func:`example_poses`, measured on a bar with :data:`EXAMPLE_TRUTH` with 1 mm noise."""
    from .scenes import yumi_bar

    scene = yumi_bar()
    obs = synthetic_observations(scene, example_poses(scene), surface_markers(scene.mesh, 20, seed=1),
                                 example_truth(scene), noise=EXAMPLE_NOISE, seed=0,
                                 pose_names=["reference", "elbows", "wrists"])
    truth = ", ".join(f"{k} = {v}" for k, v in EXAMPLE_TRUTH.items())
    write_observations(path, obs, scene, comment=(
        "pliant calibrate example: 20 markers on the default bar (pliant.scenes.yumi_bar()) at three poses,\n"
        f"measured on a bar with {truth} (SI) and 1 mm Gaussian noise (seed 0);\n"
        "made by pliant.calibrate.write_example_observations. Units: m, rad."))
    return obs


def _pose_scene(core, parameters, theta, name: str, start_x=None):
    """A twin of ``core`` with ``parameters``, solved at ``theta`` from its reference equilibrium
    (at theta0, Newton warm-started there, continuation if it fails): every pose from the same
    start, so the synthetic observations and the fit find the same branch where x(theta) has
    several (a pose reached from another pose may sit on another). With ``start_x`` (the
    equilibrium observed there), Newton starts from it instead: the branch the object was on."""
    c = core.twin()
    if start_x is not None:
        _check_solved(c.set_parameters(parameters), "the parameters")
        _check_solved(c.solve_from_guess(np.asarray(theta, dtype=np.float64),
                                         np.ascontiguousarray(start_x, dtype=np.float64).reshape(-1, 3)),
                      f"pose {name!r} from the equilibrium it was observed on")
        return c
    _check_solved(c.solve_reference(), "the reference configuration")
    _check_solved(c.set_parameters(parameters), "the parameters at the reference configuration")
    _check_solved(c.solve(np.asarray(theta, dtype=np.float64)), f"pose {name!r}")
    return c


def _check_solved(summary, what: str) -> None:
    if not summary.converged:
        raise RuntimeError(f"calibrate: statics failed for {what}: {summary.brief_report()}")


# --- the fit ---------------------------------------------------------------------------------------

def parameter_selection(core, fit) -> list[tuple[int, str]]:
    """(flat index, name) of the parameters named by ``fit`` (names or aliases, e.g. "E",
    "E_insert" for the region ``insert`` of an object of several materials, "grip_offset_left"
    for its three components, "grip_offset_left_x" for one)."""
    names = list(core.parameter_names())
    grips = list(core.grip_names())
    regions = list(core.region_names) if len(core.materials) > 1 else []
    if isinstance(fit, str):
        fit = [f for f in fit.split(",")]
    out = []
    for raw in fit:
        key = _full_name(raw.strip())
        picked = [key] if key in names else [f"{key}_{a}" for a in "xyz"] if f"{key}_x" in names else []
        if not picked:
            materials = ([f"{s}_{r}" for r in regions for s in ("E", "nu", "rho")] if regions else ["E", "nu", "rho"])
            choices = materials + ["grip_stiffness"] + [f"grip_offset_{g}" for g in grips]
            why = (f"the object has {len(regions)} material regions ({', '.join(regions)}): name the region, "
                   if regions and key in MATERIAL_PARAMETERS else "")
            raise ValueError(f"unknown parameter {raw.strip()!r} to fit; {why}choose from {', '.join(choices)} "
                             f"(or one component, e.g. grip_offset_{grips[0]}_x)")
        for name in picked:
            if any(name == n for _, n in out):
                raise ValueError(f"parameter {name!r} is named twice in the fit")
            out.append((names.index(name), name))
    if not out:
        raise ValueError("no parameter to fit")
    return out


def _kind(name: str) -> str:
    if name.startswith("grip_offset_"):
        return "grip_offset"
    per_region = region_parameter(name)
    return per_region[0] if per_region else name


@dataclass
class _Transform:
    """Fitted coordinate u of a parameter p: log p for positive ones, p in mm for offsets, p for nu."""

    kind: str

    def to_u(self, p):
        if self.kind in ("youngs_modulus", "density", "grip_stiffness"):
            return np.log(p)
        return p / OFFSET_SCALE if self.kind == "grip_offset" else p

    def to_p(self, u):
        if self.kind in ("youngs_modulus", "density", "grip_stiffness"):
            return np.exp(u)
        return u * OFFSET_SCALE if self.kind == "grip_offset" else u

    def dp_du(self, p):
        if self.kind in ("youngs_modulus", "density", "grip_stiffness"):
            return p
        return OFFSET_SCALE if self.kind == "grip_offset" else 1.0


@dataclass
class CalibrationResult:
    """A fit's outcome (SI units; residuals also in mm)."""

    parameters: SceneParameters     #: all the scene's parameters, fitted or kept
    names: list                     #: the fitted parameters' names
    values: dict                    #: name -> fitted value
    initial: dict                   #: name -> starting value
    std: dict                       #: name -> standard deviation (Gauss-Newton covariance, sigma from residuals)
    covariance: np.ndarray          #: of the fitted values, in ``names`` order
    residuals_mm: np.ndarray        #: distance of each observation from its prediction (mm), file order
    observation_labels: list        #: (pose, marker) per residual
    rms_mm: float                   #: root mean square of the residual distances (mm)
    sigma: float                    #: estimated noise per coordinate (m)
    iterations: int
    statics_solves: int
    converged: bool
    message: str
    unidentifiable: list            #: names the data cannot determine (empty when all are)
    wall_time: float                #: s
    cpu_time: float                 #: s
    cost_history: list = field(default_factory=list)  #: 1/2 |r|^2 (m^2) after each accepted step
    #: per pose, observations' order: the equilibrium (flat 3n, m) the fitted model is in at its
    #: joints, the one that reproduces its markers (the branch the object was observed on)
    equilibria: list = field(default_factory=list)

    def summary(self) -> str:
        """A table: each parameter's start, fit and standard deviation, then the residuals."""
        rows = [f"{'parameter':28s} {'start':>12s} {'fitted':>12s} {'std':>10s}"]
        for n in self.names:
            rows.append(f"{n:28s} {self.initial[n]:12.6g} {self.values[n]:12.6g} {self.std[n]:10.3g}")
        rows.append(f"residuals: rms {self.rms_mm:.3f} mm, max {self.residuals_mm.max():.3f} mm over "
                    f"{len(self.residuals_mm)} observations; noise estimate {self.sigma * 1e3:.3f} mm per coordinate")
        rows.append(f"{self.iterations} iterations, {self.statics_solves} statics solves, "
                    f"{self.wall_time * 1e3:.0f} ms; {self.message}")
        if self.unidentifiable:
            rows.append("not identifiable from these observations: " + ", ".join(self.unidentifiable))
        return "\n".join(rows)


def calibrate(scene, observations: Observations, fit=("E",), bounds: dict | None = None, initial: dict | None = None,
              max_iterations: int = 50, tolerance: float = 1e-10, warn: bool = True) -> CalibrationResult:
    """Fit the parameters named by ``fit`` (see :func:`parameter_selection`) to ``observations``
    by Levenberg-Marquardt, starting from the scene's parameters (or ``initial``: name -> value),
    within ``bounds`` (name or kind -> (low, high); defaults :data:`DEFAULT_BOUNDS`). ``scene``
    is left unchanged; apply ``result.parameters`` with ``scene.set_parameters``. Warns
    (:class:`CalibrationWarning`) naming the parameters the data cannot determine."""
    t_wall, t_cpu = time.perf_counter(), time.process_time()
    core0 = scene.core
    selection = parameter_selection(core0, fit)
    names = [n for _, n in selection]
    index = np.array([i for i, _ in selection])
    transforms = [_Transform(_kind(n)) for n in names]
    if not observations.poses:
        raise ValueError("calibrate: no observations")
    for pose in observations.poses:
        if not np.all(np.isfinite(pose.measured)) or not np.all(np.isfinite(pose.theta)):
            raise ValueError(f"calibrate: pose {pose.name!r} has a NaN or infinite measurement or joint value")
    m = 3 * observations.count
    if m < len(names):
        raise ValueError(f"calibrate: {observations.count} observations ({m} coordinates) cannot determine "
                         f"{len(names)} parameters")
    p_full = np.asarray(core0.parameters.to_vector(), dtype=np.float64)
    for name, value in (initial or {}).items():
        key = _full_name(name)
        if key not in names:
            raise ValueError(f"calibrate: initial value for {name!r}, which is not fitted ({', '.join(names)})")
        p_full[index[names.index(key)]] = float(value)
    lo, hi = [], []
    for n, t in zip(names, transforms):
        b = (bounds or {}).get(n, (bounds or {}).get(t.kind, DEFAULT_BOUNDS[t.kind]))
        b = (float(b[0]), float(b[1]))
        if not b[0] < b[1]:
            raise ValueError(f"calibrate: bounds of {n} must be (low, high) with low < high, got {b}")
        if t.kind in ("youngs_modulus", "density", "grip_stiffness") and not b[0] > 0:
            raise ValueError(f"calibrate: the lower bound of {n} must be positive, got {b[0]}")
        lo.append(t.to_u(b[0]))
        hi.append(t.to_u(b[1]))
    lo, hi = np.array(lo), np.array(hi)
    num_grips = len(core0.grip_names())

    def params_from(u):
        p = p_full.copy()
        p[index] = [t.to_p(v) for t, v in zip(transforms, u)]
        return core0.parameters.from_vector(p, num_grips, len(core0.materials))

    u = np.clip([t.to_u(p_full[i]) for t, i in zip(transforms, index)], lo, hi)
    # one scene per pose, each staying at its configuration while the parameters move
    start = params_from(u)
    cores = [_pose_scene(core0, start, pose.theta, pose.name, pose.start_x) for pose in observations.poses]
    solves0 = sum(c.statics_solves for c in cores)

    def residuals():
        out = []
        for c, pose in zip(cores, observations.poses):
            x = c.positions
            out.append(np.array([b.position(x) for b in pose.bindings]) - pose.measured)
        return np.concatenate(out).reshape(-1)

    def jacobian(u):
        dpdu = np.array([t.dp_du(t.to_p(v)) for t, v in zip(transforms, u)])
        rows = []
        for c, pose in zip(cores, observations.poses):
            S = np.asarray(c.parameter_sensitivity())[:, index].reshape(-1, 3, len(index))
            rows.append(np.concatenate([np.einsum("k,kij->ij", b.weights, S[b.nodes]) for b in pose.bindings]))
        return np.concatenate(rows) * dpdu

    def move_to(u):
        p = params_from(u)
        return all(c.set_parameters(p).converged for c in cores)

    r = residuals()
    cost = 0.5 * r @ r
    J = jacobian(u)
    # the equilibria at u, kept as they were: re-solving at u after rejected trials starts from
    # the last trial's state, which may be on another branch
    def pose_states():
        return [np.array(c.positions, dtype=np.float64).reshape(-1) for c in cores]

    at_u_x = pose_states()
    damping, iterations, converged, message = 1e-3, 0, False, "iteration limit reached"
    at_u = True  # the pose scenes hold the state at u
    history = [cost]
    while iterations < max_iterations:
        g = J.T @ r
        A = J.T @ J
        diag = np.maximum(np.diag(A), 1e-12 * max(np.max(np.diag(A)), 1e-300))
        # an entry at its bound whose gradient pushes outward is held there
        free = ~(((u <= lo) & (g > 0)) | ((u >= hi) & (g < 0)))
        if not np.any(free) or np.max(np.abs(g[free]) / np.sqrt(diag[free])) <= tolerance * max(np.sqrt(2 * cost), 1e-300):
            converged, message = True, "converged (gradient)"
            break
        accepted = False
        for _ in range(MAX_REJECTED_STEPS):
            step = np.zeros_like(u)
            Af = A[np.ix_(free, free)] + damping * np.diag(diag[free])
            step[free] = np.linalg.solve(Af, -g[free])
            trial = np.clip(u + step, lo, hi)
            if np.max(np.abs(trial - u)) <= STEP_TOLERANCE:
                break
            # a rejected trial leaves the pose scenes there: the next trial starts from it
            at_u = False
            if move_to(trial):
                r_trial = residuals()
                cost_trial = 0.5 * r_trial @ r_trial
                if cost_trial < cost:
                    accepted = True
                    break
            damping *= 4.0
        iterations += 1
        if not accepted:
            converged, message = True, "converged (step)" if damping < 1e6 else "stopped: no step decreases the misfit"
            break
        at_u = True
        decrease = cost - cost_trial
        u, r, cost = trial, r_trial, cost_trial
        at_u_x = pose_states()
        J = jacobian(u)
        history.append(cost)
        damping = max(damping / 3.0, 1e-12)
        if decrease <= tolerance * cost or cost == 0.0:
            converged, message = True, "converged (misfit)"
            break

    if not at_u:
        move_to(u)
    fitted = params_from(u)
    p_fit = np.asarray(fitted.to_vector())[index]
    # Gauss-Newton covariance, the noise variance estimated from the residuals
    dof = m - len(names)
    sigma2 = 2 * cost / dof if dof > 0 else float("nan")
    cov_u = sigma2 * np.linalg.pinv(J.T @ J)
    dpdu = np.array([t.dp_du(p) for t, p in zip(transforms, p_fit)])
    cov = cov_u * np.outer(dpdu, dpdu)
    unidentifiable = _unidentifiable(J, names)
    if unidentifiable and warn:
        warnings.warn(f"calibrate: these parameters cannot be told apart by the observations (their effects on "
                      f"the marker positions are nearly dependent): {', '.join(unidentifiable)}; fix some of them "
                      "(e.g. rho from the object's weight) or observe more. Their values and standard deviations "
                      "are not meaningful.", CalibrationWarning, stacklevel=2)
    dist = np.linalg.norm(r.reshape(-1, 3), axis=1) * 1e3
    labels = [(p.name, mk) for p in observations.poses for mk in p.markers]
    return CalibrationResult(
        parameters=fitted, names=names, values=dict(zip(names, p_fit.tolist())),
        initial={n: float(p_full[i]) for n, i in zip(names, index)},
        std={n: float(math.sqrt(max(cov[k, k], 0.0))) for k, n in enumerate(names)}, covariance=cov,
        residuals_mm=dist, observation_labels=labels, rms_mm=float(np.sqrt(np.mean(dist**2))),
        sigma=float(math.sqrt(sigma2)) if dof > 0 else float("nan"), iterations=iterations,
        statics_solves=sum(c.statics_solves for c in cores) - solves0, converged=converged, message=message,
        unidentifiable=unidentifiable, wall_time=time.perf_counter() - t_wall, cpu_time=time.process_time() - t_cpu,
        cost_history=history, equilibria=at_u_x)


def _unidentifiable(J: np.ndarray, names: list) -> list:
    """Parameters taking part in a direction the Jacobian (columns normalised) nearly cannot see."""
    norms = np.linalg.norm(J, axis=0)
    out = [n for n, c in zip(names, norms) if not c > 0]
    live = norms > 0
    if np.count_nonzero(live) >= 2:
        _, s, Vt = np.linalg.svd(J[:, live] / norms[live], full_matrices=False)
        live_names = [n for n, ok in zip(names, live) if ok]
        for k in np.flatnonzero(s < IDENTIFIABILITY_THRESHOLD * s[0]):
            out += [n for n, v in zip(live_names, Vt[k]) if abs(v) > 0.2 and n not in out]
    return [n for n in names if n in out]


# --- the fitted scene as a scene file ----------------------------------------------------------------

def fitted_scene_document(scene, parameters, out_path) -> dict:
    """The scene file (as a dict) of ``scene`` with ``parameters`` (see
    :func:`pliant.scene_file.scene_document`)."""
    return scene_document(scene, out_path, parameters=parameters,
                          name=None if scene.info.get("file") else f"{scene.name}_calibrated")


def write_fitted_scene(path, scene, result: CalibrationResult, source: str = "") -> None:
    """Write the fitted scene as a scene file (see :func:`fitted_scene_document`) that
    ``pliant.scenes.load_scene``, sequences (``scene: FILE``) and ``pliant gui --scene FILE`` load."""
    import yaml

    doc = fitted_scene_document(scene, result.parameters, path)
    head = [f"# written by pliant calibrate{' from ' + source if source else ''}: "
            f"{len(result.residuals_mm)} observations, rms residual {result.rms_mm:.3f} mm"]
    for n in result.names:
        head.append(f"#   {n} = {result.values[n]:.6g} +- {result.std[n]:.3g}")
    if result.unidentifiable:
        head.append("#   not identifiable from the observations: " + ", ".join(result.unidentifiable))
    # grip node lists on one line each: a scene file stays readable
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)
    Path(path).write_text("\n".join(head) + "\n" + text)


# --- the closed loop --------------------------------------------------------------------------

class ClosedLoop:
    """Sim-to-real correction while a controller shapes the object: marker positions of the real
    object, measured with the robot at known joints (motion capture, a depth pipeline), are fed
    to :meth:`observe` from any thread; each call refits the parameters named by ``fit`` to the
    observations kept so far and hands them to the controller, which re-solves the object where
    the robot is under them and re-targets, so the real object ends up shaped by a model that
    matches it::

        ctl = pliant.control.Controller(scene)
        loop = pliant.calibrate.ClosedLoop(ctl, fit=("E",))
        with ctl:
            ctl.set_target(node, target)
            ...
            result = loop.observe(theta_measured, markers, positions)   # a CalibrationResult

    ``controller`` is a :class:`pliant.control.Controller` or a :class:`pliant.gui.ShapingSession`
    (anything with ``set_parameters(parameters, observed=(theta, x))``, ``published_twin`` and
    ``state``). The fits run on scenes
    of their own (twins of the published state), in the calling thread, while the controller goes
    on. Each pose starts from the equilibrium the model had there when observed (the published x,
    when the observed joints are within ``match`` rad of the published ones, or ``x`` if given;
    else from the reference configuration), so the fit follows the branch the robot moved the
    object along. The ``keep`` latest poses are kept. A fit that fails (statics at a pose) raises,
    and neither the observation nor new parameters are kept. The controller gets, with the
    parameters, the equilibrium the fit found at the newest pose (the one matching its markers),
    so its model moves onto the branch the real object is on if it was on another (a bar held at
    both ends can bow up or down under the same joints).
    """

    def __init__(self, controller, fit=("E",), bounds: dict | None = None, keep: int = 8, match: float = 0.02,
                 warn: bool = True) -> None:
        if int(keep) < 1:
            raise ValueError(f"ClosedLoop: keep must be at least 1, got {keep}")
        if not float(match) >= 0:
            raise ValueError(f"ClosedLoop: match must be a non-negative number of radians, got {match}")
        self.controller = controller
        # "E,nu" as calibrate() takes it (a string is not a sequence of names)
        self.fit = tuple(f.strip() for f in fit.split(",")) if isinstance(fit, str) else tuple(fit)
        self.bounds = bounds
        self.keep = int(keep)
        self.match = float(match)
        self.warn = bool(warn)
        self._model = controller.published_twin()  # the fits' scene: the controller owns its own
        parameter_selection(self._model, self.fit)  # names checked now, not at the first observation
        self._nq = len(np.asarray(self._model.theta))
        self._poses: list[PoseObservations] = []
        self._count = 0
        self._lock = threading.Lock()
        #: every fit made, oldest first
        self.results: list[CalibrationResult] = []

    @property
    def parameters(self) -> SceneParameters:
        """The parameters of the last fit (the scene's, before any)."""
        return self._model.parameters

    @property
    def poses(self) -> list:
        """The observations kept (PoseObservations, oldest first)."""
        return list(self._poses)

    def _published(self):
        state = self.controller.state
        return state() if callable(state) else state

    def observe(self, theta, markers, measured, x=None, name: str | None = None) -> CalibrationResult:
        """Add the markers (MarkerBinding list) measured at ``measured`` ((k, 3) m, robot base
        frame) with the robot at ``theta`` (rad), refit, and hand the fitted parameters to the
        controller. Returns the fit."""
        theta = np.asarray(theta, dtype=np.float64).reshape(-1)
        measured = np.asarray(measured, dtype=np.float64)
        markers = list(markers)
        if theta.size != self._nq or not np.all(np.isfinite(theta)):
            raise ValueError(f"ClosedLoop.observe: theta must be {self._nq} finite joint angles (rad), got {theta.size}")
        if not markers or not all(isinstance(m, MarkerBinding) for m in markers):
            raise ValueError("ClosedLoop.observe: markers must be a non-empty list of MarkerBinding")
        if measured.shape != (len(markers), 3) or not np.all(np.isfinite(measured)):
            raise ValueError(f"ClosedLoop.observe: measured must be ({len(markers)}, 3) finite positions (m), "
                             f"got shape {measured.shape}")
        if x is None:
            published = self._published()
            if len(published.theta) == theta.size and np.max(np.abs(published.theta - theta)) <= self.match:
                x = np.asarray(published.x).reshape(-1, 3)
        with self._lock:
            self._count += 1
            pose = PoseObservations(name or f"observation{self._count}", theta,
                                    [f"m{k:02d}" for k in range(len(markers))], markers, measured,
                                    start_x=None if x is None else np.array(x, dtype=np.float64).reshape(-1, 3))
            poses = (self._poses + [pose])[-self.keep:]
            result = calibrate(types.SimpleNamespace(core=self._model), Observations(poses), fit=self.fit,
                               bounds=self.bounds, warn=self.warn)
            _check_solved(self._model.set_parameters(result.parameters), "the fitted parameters")
            # with the state the fit found at this pose: the model goes onto the branch the
            # object was observed on, where x(theta) has several
            self.controller.set_parameters(result.parameters, observed=(theta, result.equilibria[-1]))
            self._poses = poses
            self.results.append(result)
        return result
