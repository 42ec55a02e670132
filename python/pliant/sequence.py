"""Posing sequences: YAML files of timed steps, run headless with the interactive controller.

Format (all keys but ``steps`` optional; SI units, times in seconds from the start)::

    scene: yumi_bar            # yumi_bar | yumi_frame | {bar_mesh: path/to/bar.msh} | part.yaml
    # (a scene file: any object and robot, see pliant.scene_file)
    # or any two-armed robot holding a bar (paths relative to this file; reference in rad,
    # default the robot's zero configuration clamped into its limits):
    #   scene: {urdf: robot.urdf, grasp_links: [left_tool, right_tool], reference: [...],
    #           collision_spheres: spheres.txt, bar_mesh: bar.msh}
    optimizer: {method: gauss_newton, max_step: 0.2}   # any pliant.control.OptimizerOptions field
    duration: 20.0             # seconds to run (default: last step + 2 s)
    sample_period: 0.02        # s between recorded samples
    steps:
      - at: 0.0
        targets:               # node targets: a node index or the node nearest a rest point
          - {node: 120, target: [0.45, 0.0, 0.40]}
          - {near: [0.45, 0.10, 0.35], offset: [0.0, 0.0, 0.03]}   # target = current + offset
        ramp: 1.0              # optional: move the targets there linearly over 1 s (a drag)
      - at: 4.0
        centerline: [[0.45, 0.16, 0.35], [0.45, 0.0, 0.38], [0.45, -0.16, 0.35]]   # bars only
      - at: 8.0
        centerline: {s_curve: 0.025}   # the Fig. 5 S of that amplitude (m)
      - at: 12.0
        clear: true            # remove all targets
      - at: 15.0
        note: hold             # a marker; nothing changes

Errors in the file raise :class:`SequenceError` naming the file, the line and the bad key or value.
Running writes a results folder: ``joints.csv`` (time, 14 angles rad: the controller's published
path, within its velocity and acceleration limits), ``error.csv`` (time, mean error mm, editing
flag, status, stability margin 1/s^2, snap-throughs so far), ``final.npz`` and ``final.vtu`` (the
solved state), ``error.png`` (error vs time, edits shaded) and ``joints.png``; with streaming,
``streamed.csv`` (the references sent and the joints measured).
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from . import yaml_input

__all__ = ["Sequence", "Step", "SequenceError", "load_sequence", "run_sequence", "SequenceResult"]

TOP_KEYS = {"scene", "optimizer", "duration", "sample_period", "steps", "name"}
SCENE_KEYS = {"bar_mesh", "urdf", "grasp_links", "reference", "collision_spheres"}
STEP_KEYS = {"at", "targets", "ramp", "centerline", "clear", "note"}
TARGET_KEYS = {"node", "near", "target", "offset"}


class SequenceError(ValueError):
    """A malformed sequence file: the message names the file, line and the offending key or value."""


@dataclass
class Step:
    at: float
    line: int
    targets: list = field(default_factory=list)  # (node or near-point, target or None, offset or None)
    ramp: float = 0.0
    centerline: object = None                    # (p, 3) array, or ("s_curve", amplitude)
    clear: bool = False
    note: str = ""


@dataclass
class Sequence:
    path: str
    scene: object
    optimizer: dict
    duration: float
    sample_period: float
    steps: list
    name: str


# the shared readers (pliant.yaml_input), raising SequenceError
_err, _number, _point, _mapping, _check_keys, _file = yaml_input.raising(SequenceError)
_py = yaml_input.value


def _scene_mapping(path, node) -> dict:
    """A scene given by files: {bar_mesh} for YuMi with another bar, or {urdf, grasp_links, ...}."""
    items = _mapping(path, node, "the scene")
    _check_keys(path, items, SCENE_KEYS, "the scene")

    def file(key):
        return yaml_input.file_path(path, items[key][1], f"scene: {key}", SequenceError)

    scene = {k: file(k) for k in ("bar_mesh", "urdf", "collision_spheres") if k in items}
    if "urdf" not in items:
        for key in ("grasp_links", "reference", "collision_spheres"):
            if key in items:
                _err(path, items[key][1], f"scene: {key} is for a robot given by 'urdf'")
        if not scene:
            _err(path, node, "the scene mapping needs bar_mesh or urdf")
        return scene
    from .robots import Robot

    try:
        robot = Robot.from_urdf(scene["urdf"], scene.get("collision_spheres"))
    except ValueError as e:
        _err(path, items["urdf"][1], f"scene: {e}")
    if "grasp_links" not in items:
        _err(path, node, "scene: a urdf robot needs grasp_links: [left link, right link]")
    gn = items["grasp_links"][1]
    gv = _py(gn)
    if not (isinstance(gv, list) and len(gv) == 2 and all(isinstance(g, str) for g in gv)):
        _err(path, gn, f"scene: grasp_links must be two link names [left, right], got {gv!r}")
    for g, gnode in zip(gv, gn.value):
        if g not in robot.link_names:
            _err(path, gnode, f"scene: the robot has no link {g!r}; links: {', '.join(robot.link_names)}")
    scene["grasp_links"] = list(gv)
    if "reference" in items:
        rn = items["reference"][1]
        rv = _py(rn)
        if not (isinstance(rv, list) and len(rv) == robot.nq and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rv)):
            _err(path, rn, f"scene: reference must be {robot.nq} joint values (rad) in the order {', '.join(robot.joint_names)}")
        q = np.array(rv, dtype=np.float64)
        if not robot.within_limits(q):
            _err(path, rn, "scene: reference is outside the joint limits")
        scene["reference"] = q.tolist()
    return scene


def _name(path, node) -> str:
    """The sequence's name: it names the default results folder, so a plain file name only."""
    v = _py(node)
    if not isinstance(v, (str, int, float)) or isinstance(v, bool):
        _err(path, node, f"name must be a plain text, got {type(v).__name__}")
    v = str(v)
    if not v or len(v) > 200 or v in (".", "..") or any(c in v for c in "/\\\0"):
        _err(path, node, f"name must be a file name of 1-200 characters without / or \\ (it names the results "
                         f"folder), got {v[:60]!r}")
    return v


def load_sequence(path) -> Sequence:
    """Parse and check a sequence file. @raises SequenceError, FileNotFoundError."""
    path = str(path)
    root, top = yaml_input.read_mapping(path, "a sequence file", "the sequence", SequenceError)
    if "stream" in top:
        _err(path, top["stream"][0], "streaming is chosen when the sequence runs (pliant pose --stream TARGET, "
                                     "or run_sequence(stream=...)), not in the file")
    _check_keys(path, top, TOP_KEYS, "the sequence")
    if "steps" not in top:
        _err(path, root, "missing key 'steps'")
    scene = "yumi_bar"
    if "scene" in top:
        sv = _py(top["scene"][1])
        if isinstance(sv, str) and sv.lower().endswith((".yaml", ".yml")):
            from .scene_file import read_scene_file

            scene_file = yaml_input.file_path(path, top["scene"][1], "scene", SequenceError)
            read_scene_file(scene_file)  # its mistakes are found now, with its own file and line
            scene = {"scene_file": scene_file}
        elif isinstance(sv, str):
            if sv not in ("yumi_bar", "yumi_frame"):
                _err(path, top["scene"][1], f"unknown scene {sv!r} (yumi_bar, yumi_frame, a scene file "
                                            "FILE.yaml or {bar_mesh: PATH})")
            scene = sv
        elif isinstance(sv, dict):
            scene = _scene_mapping(path, top["scene"][1])
        else:
            _err(path, top["scene"][1], f"scene must be yumi_bar, yumi_frame or a mapping ({', '.join(sorted(SCENE_KEYS))}), "
                                        f"got {sv!r}")
    optimizer = {"method": "gauss_newton"}
    if "optimizer" in top:
        on = top["optimizer"][1]
        if not isinstance(on, yaml.MappingNode):
            _err(path, on, "optimizer must be a mapping of OptimizerOptions fields")
        from . import control

        # a number field written 1e-4 (no dot) is the number, not text
        defaults = control.OptimizerOptions()
        ov = {}
        for kn, vn in on.value:
            k = _py(kn)
            ov[k] = yaml_input.scalar(vn) if isinstance(getattr(defaults, str(k), None), float) else _py(vn)

        try:
            control.make_options(**{**optimizer, **ov})
        except (ValueError, TypeError) as e:
            _err(path, top["optimizer"][1], f"bad optimizer options: {e}")
        optimizer.update(ov)
    sample_period = _number(path, top["sample_period"][1], "sample_period", True) if "sample_period" in top else 0.02
    steps_node = top["steps"][1]
    if not isinstance(steps_node, yaml.SequenceNode) or not steps_node.value:
        _err(path, steps_node, "steps must be a non-empty list")
    steps = []
    for i, sn in enumerate(steps_node.value, start=1):
        items = _mapping(path, sn, f"step {i}")
        _check_keys(path, items, STEP_KEYS, f"step {i}")
        if "at" not in items:
            _err(path, sn, f"step {i} needs 'at' (seconds from the start)")
        step = Step(at=_number(path, items["at"][1], f"step {i}: at"), line=sn.start_mark.line + 1)
        if step.at < 0:
            _err(path, items["at"][1], f"step {i}: at must be >= 0")
        if steps and step.at < steps[-1].at:
            _err(path, items["at"][1], f"step {i}: steps must be in time order ({step.at} < {steps[-1].at})")
        if "targets" in items:
            tn = items["targets"][1]
            if not isinstance(tn, yaml.SequenceNode) or not tn.value:
                _err(path, tn, f"step {i}: targets must be a non-empty list")
            for t in tn.value:
                ti = _mapping(path, t, f"a target of step {i}")
                _check_keys(path, ti, TARGET_KEYS, f"a target of step {i}")
                if ("node" in ti) == ("near" in ti):
                    _err(path, t, f"step {i}: a target needs exactly one of 'node' or 'near'")
                if ("target" in ti) == ("offset" in ti):
                    _err(path, t, f"step {i}: a target needs exactly one of 'target' or 'offset'")
                if "node" in ti:
                    nv = _py(ti["node"][1])
                    if isinstance(nv, bool) or not isinstance(nv, int) or nv < 0:
                        _err(path, ti["node"][1], f"step {i}: node must be a node index >= 0, got {nv!r}")
                    who = int(nv)
                else:
                    who = _point(path, ti["near"][1], f"step {i}: near")
                tgt = _point(path, ti["target"][1], f"step {i}: target") if "target" in ti else None
                off = _point(path, ti["offset"][1], f"step {i}: offset") if "offset" in ti else None
                step.targets.append((who, tgt, off, t.start_mark.line + 1))
        if "ramp" in items:
            step.ramp = _number(path, items["ramp"][1], f"step {i}: ramp", True)
            if not step.targets:
                _err(path, items["ramp"][1], f"step {i}: ramp needs targets to move")
        if "centerline" in items:
            cn = items["centerline"][1]
            cv = _py(cn)
            if isinstance(cv, dict) and set(cv) == {"s_curve"}:
                step.centerline = ("s_curve", _number(path, cn.value[0][1], f"step {i}: s_curve amplitude"))
            else:
                if not isinstance(cv, list) or len(cv) < 2:
                    _err(path, cn, f"step {i}: centerline must be a list of >= 2 points or {{s_curve: amplitude}}")
                step.centerline = np.array([_point(path, p, f"step {i}: centerline point") for p in cn.value])
        if "clear" in items:
            cv = _py(items["clear"][1])
            if not isinstance(cv, bool):
                _err(path, items["clear"][1], f"step {i}: clear must be true or false")
            step.clear = cv
        if "note" in items:
            step.note = str(_py(items["note"][1]))
        steps.append(step)
    duration = _number(path, top["duration"][1], "duration", True) if "duration" in top else steps[-1].at + 2.0
    if duration < steps[-1].at:
        _err(path, top["duration"][1], f"duration {duration} ends before the last step at {steps[-1].at}")
    name = _name(path, top["name"][1]) if "name" in top else Path(path).stem
    return Sequence(path, scene, optimizer, duration, sample_period, steps, name)


@dataclass
class SequenceResult:
    folder: Path
    times: np.ndarray        #: (k,) s
    thetas: np.ndarray       #: (k, 14) rad
    errors: np.ndarray       #: (k,) m (NaN while no target is set)
    editing: np.ndarray      #: (k,) bool: targets were being changed
    final_error: float       #: m
    scene: object
    statuses: list = field(default_factory=list)  #: (k,) status text ("working", "converged", ...)
    margins: np.ndarray = None   #: (k,) stability margin (1/s^2)
    snaps: np.ndarray = None     #: (k,) snap-throughs detected so far
    path_limits: object = None   #: the controller's PathLimits (velocity rad/s, acceleration rad/s^2)
    #: streaming to the simulated controller: what it judged of the references it received, per
    #: arm: max_step_ratio (largest step over one cycle's allowed motion, <= 1 safe),
    #: step_violations, limit_violations, max_velocity ((7,) rad/s, over its own 4 ms cycles)
    streamed: dict | None = None

    @property
    def final_status(self) -> str:
        return self.statuses[-1] if self.statuses else ""

    def peak_speed_ratio(self) -> float:
        """Largest joint speed of joints.csv over its limit (<= 1 for a path the robot can follow)."""
        if len(self.times) < 2:
            return 0.0
        v = np.diff(self.thetas, axis=0) / np.diff(self.times)[:, None]
        return float(np.max(np.abs(v) / self.path_limits.max_velocity))


def build_scene(spec, material=None, mesh=None):
    """The scene a sequence's ``scene`` value names (``Sequence.scene``), solved at theta0, with
    the object's material (a :class:`pliant.statics.Material`, or for a scene file one per region of
    its mesh) and, for the bar scenes, its mesh
    (a TetMesh) replaced when given. A mesh for another scene is a ValueError."""
    from . import scenes
    from .mesh import load_mesh

    is_bar = spec in ("yumi_bar", None) or (isinstance(spec, dict) and "scene_file" not in spec)
    if mesh is not None and not is_bar:
        raise ValueError(f"a mesh replaces the bar of a bar scene; scene {spec!r} names its own object")
    if spec == "yumi_frame":
        return scenes.yumi_frame(material=material)
    if isinstance(spec, dict) and "scene_file" in spec:
        return scenes.load_scene(spec["scene_file"], material=material)
    if isinstance(spec, dict):
        if mesh is None and "bar_mesh" in spec:
            mesh = load_mesh(spec["bar_mesh"])
        if "urdf" not in spec:
            return scenes.yumi_bar(mesh=mesh, material=material)
        from .robots import Robot

        robot = Robot.from_urdf(spec["urdf"], spec.get("collision_spheres"))
        reference = spec.get("reference")
        return scenes.robot_bar(robot, spec["grasp_links"], None if reference is None else np.array(reference),
                                mesh=mesh, material=material, name=Path(spec["urdf"]).stem + "_bar")
    return scenes.yumi_bar(mesh=mesh, material=material)


def resolve_targets(seq: Sequence, mesh) -> list:
    """Per step, its targets as (node, target or None, offset or None): a node given by index is
    checked against the mesh, one given by a rest point is the node nearest it."""
    rest = mesh.rest_positions
    out = []
    for s in seq.steps:
        resolved = []
        for who, tgt, off, line in s.targets:
            if isinstance(who, int):
                if who >= mesh.num_nodes:
                    raise SequenceError(f"{seq.path}:{line}: node {who} outside [0, {mesh.num_nodes})")
                node = who
            else:
                node = int(np.argmin(np.linalg.norm(rest - who, axis=1)))
            resolved.append((node, tgt, off))
        out.append(resolved)
    return out


def run_sequence(seq: Sequence, out_dir, time_scale: float = 1.0, progress=None, stream: str | None = None) -> SequenceResult:
    """Run a sequence in real time (``time_scale`` < 1 runs it faster) with the interactive
    controller, recording samples, and write the results folder.

    ``stream``: None, ``"sim"`` (stream to pliant's simulated YuMi controller on 127.0.0.1), or a
    controller IP address (a real YuMi running EGM joint mode; see README "Streaming to the
    robot"). The streamed joints follow the optimizer within the streamer's velocity and
    acceleration limits; the measured joints go to ``streamed.csv``."""
    from . import control

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scene = build_scene(seq.scene)
    if stream is not None and scene.robot.nq != 14:
        raise SequenceError(f"{seq.path}: streaming sends YuMi's 14 joints; this scene's robot has {scene.robot.nq}")
    uses_centerline = any(s.centerline is not None for s in seq.steps)
    if uses_centerline and scene.axis is None:
        raise SequenceError(f"{seq.path}: centre-line steps need a bar scene, not {seq.scene!r}")
    if stream is not None and time_scale != 1.0:
        raise SequenceError(f"{seq.path}: a streamed sequence runs in real time (time_scale 1), not {time_scale:g}")
    opts = dict(seq.optimizer)
    method = opts.pop("method", "gauss_newton")
    # the published path is limited in the session's time, however fast the script runs
    ctl = control.Controller(scene, method=method, centerline=uses_centerline, clock_rate=1.0 / time_scale, **opts)
    for s, resolved in zip(seq.steps, resolve_targets(seq, scene.mesh)):
        s.targets = resolved
    times, thetas, errors, editing, statuses, margins, snaps = [], [], [], [], [], [], []
    pending = list(seq.steps)
    ramps = []  # (node, start point, end point, t0, t1)
    edit_windows = []
    import contextlib

    from . import stream as _stream

    measured = []
    if stream is None:
        link = contextlib.nullcontext((None, None))
    elif stream == "sim":  # the simulated robot starts where the scene is, holding the object
        link = _stream.loopback(sim={"initial": scene.core.theta})
    else:
        link = contextlib.nullcontext((_stream.EgmStreamer(controller_address=stream).start(), None))
    next_sample = 0.0
    streamed = None
    with link as (streamer, sim):
        try:
            if streamer is not None:
                if not streamer.wait_for_session(timeout=30.0):
                    raise SequenceError(f"{seq.path}: no EGM session with the controller within 30 s")
                why = control.start_mismatch(streamer.measured, scene.core.theta, scene.robot.joint_names)
                if why is not None:
                    raise SequenceError(f"{seq.path}: {why}")
            with ctl:  # the session's clock and the controller's path start together
                t0 = time.perf_counter()
                while True:
                    t = (time.perf_counter() - t0) / time_scale
                    while pending and pending[0].at <= t:
                        _apply_step(pending.pop(0), ctl, uses_centerline, ramps, edit_windows)
                    for ramp in list(ramps):
                        node, a, b, ta, tb = ramp
                        f = min(1.0, max(0.0, (t - ta) / (tb - ta)))
                        ctl.set_target(node, a + f * (b - a))
                        if f >= 1.0:
                            ramps.remove(ramp)
                    st = ctl.state
                    if streamer is not None:
                        # the streamer's generator steps the same profile within the same limits
                        # toward the controller's goal: the arm moves along the published path
                        streamer.set_target(st.goal)
                    if t >= next_sample:
                        if streamer is not None:
                            measured.append((t, np.asarray(streamer.commanded, dtype=np.float64).copy(),
                                             np.asarray(streamer.measured, dtype=np.float64).copy()))
                        # samples in the path's own time: joints.csv is the path the robot follows
                        times.append(st.time)
                        thetas.append(st.theta.copy())
                        errors.append(st.error)
                        statuses.append(st.status_text)
                        margins.append(st.stability_margin)
                        snaps.append(st.snap_throughs)
                        editing.append(any(w0 <= t <= w1 for w0, w1 in edit_windows))
                        next_sample += seq.sample_period
                        if progress is not None:
                            progress(t, seq.duration, st.error)
                    if t >= seq.duration:
                        break
                    time.sleep(min(0.002, seq.sample_period / 4) * time_scale)
        finally:
            if streamer is not None and stream != "sim":
                streamer.stop()
            if sim is not None:  # judged on the controller's own clock, not this loop's sampling
                stats = sim.statistics()
                streamed = {arm: {k: stats[arm][k] for k in ("max_step_ratio", "step_violations",
                                                           "limit_violations", "max_velocity")}
                            for arm in ("left", "right") if arm in stats}
    if measured:
        with open(out / "streamed.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time_s"] + [f"{n}_commanded_rad" for n in scene.robot.joint_names]
                       + [f"{n}_measured_rad" for n in scene.robot.joint_names])
            for t, c, m in measured:
                w.writerow([f"{t:.6f}"] + [repr(float(v)) for v in c] + [repr(float(v)) for v in m])
    # a path sample can be read twice between two cycles: keep one per path time
    keep = np.concatenate([[True], np.diff(np.array(times)) > 0]) if times else np.zeros(0, dtype=bool)
    pick = lambda a: [v for v, k in zip(a, keep) if k]  # noqa: E731
    res = SequenceResult(out, np.array(pick(times)), np.array(pick(thetas)), np.array(pick(errors)),
                         np.array(pick(editing)), float(errors[-1]), scene, pick(statuses), np.array(pick(margins)),
                         np.array(pick(snaps)), ctl.path_limits, streamed)
    _write_results(seq, res, ctl, edit_windows)
    return res


def _apply_step(s: Step, ctl, uses_centerline: bool, ramps: list, edit_windows: list) -> None:
    from .scenes import s_curve

    x = ctl.state.x
    if s.clear:
        ctl.clear_targets()
        if uses_centerline:
            ctl.set_centerline(np.zeros((0, 3)))
        ramps.clear()
    for node, tgt, off in s.targets:
        end = tgt if tgt is not None else x[node] + off
        if s.ramp > 0:
            ramps.append((node, ctl.targets.get(node, x[node]), end, s.at, s.at + s.ramp))
        else:
            ctl.set_target(node, end)
    if s.centerline is not None:
        if isinstance(s.centerline, tuple):
            curve = s_curve(ctl.centerline, amplitude=s.centerline[1])
        else:
            curve = s.centerline
        ctl.set_centerline(curve)
    edit_windows.append((s.at, s.at + max(s.ramp, 0.1)))


def _write_results(seq, res: SequenceResult, ctl, edit_windows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = res.scene.robot.joint_names
    with open(res.folder / "joints.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s"] + [f"{n}_rad" for n in names])
        for t, th in zip(res.times, res.thetas):
            w.writerow([f"{t:.6f}"] + [repr(float(v)) for v in th])
    with open(res.folder / "error.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "mean_error_mm", "editing", "status", "stability_margin_per_s2", "snap_throughs"])
        for t, e, ed, st, mg, sn in zip(res.times, res.errors, res.editing, res.statuses, res.margins, res.snaps):
            w.writerow([f"{t:.6f}", "" if np.isnan(e) else repr(float(e) * 1e3), int(ed), st, repr(float(mg)), int(sn)])
    res.scene.export(res.folder / "final.npz")
    res.scene.export(res.folder / "final.vtu")
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for w0, w1 in edit_windows:
        ax.axvspan(w0, w1, color="red", alpha=0.2, lw=0)
    ax.plot(res.times, res.errors * 1e3, lw=1.2)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean target error (mm)")
    ax.set_title(f"{seq.name}: error (red: targets being changed)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(res.folder / "error.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 4))
    for k in range(res.thetas.shape[1]):
        ax.plot(res.times, np.degrees(res.thetas[:, k]), lw=1, label=names[k])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (deg)")
    ax.legend(ncol=4, fontsize=6)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(res.folder / "joints.png", dpi=110)
    plt.close(fig)
