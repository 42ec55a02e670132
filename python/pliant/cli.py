"""The ``pliant`` command.

Exit codes: 0 success, 1 the computation ran but failed (e.g. statics did not converge),
2 bad arguments or bad input files (reported in one line, without a traceback).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from .outputs import writing

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """A user mistake: reported in one line, exit code 2."""


def check_output_file(path: str | None, option: str) -> None:
    """Fail before any work when ``path`` (given by ``option``) cannot be written: its folder is
    missing or not writable, or it names a folder."""
    if not path:
        return
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {path}: is a directory, not a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{option} {path}: folder {parent} is not writable")


def check_output_folder(path: str, option: str) -> None:
    """Fail before any work when the results folder ``path`` cannot be made or written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder")
    parent = p if p.exists() else (p.parent if str(p.parent) else Path("."))
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{option} {path}: {parent} is not writable")


def _positive_finite(value: float, option: str) -> float:
    if not (value > 0 and math.isfinite(value)):
        raise UsageError(f"{option} must be a positive finite number, got {value}")
    return value


def _bar_with_cells_across(n: int):
    """make_bar(n), a size it refuses named as the option's."""
    from .mesh import make_bar

    try:
        return make_bar(n)
    except ValueError as e:
        raise UsageError(f"--cells-across {n}: {e}") from None


def _statics_bar(mesh_path: str | None, cells_across: int | None):
    """The anchored bar of ``pliant demo --statics``: the shipped mesh, a file or a refinement."""
    from .mesh import default_bar, load_mesh
    from .scenes import anchored_bar

    if mesh_path is not None and cells_across is not None:
        raise UsageError("--mesh and --cells-across are exclusive")
    if mesh_path is not None:
        mesh = load_mesh(mesh_path)
    elif cells_across is not None:
        if cells_across < 1:
            raise UsageError("--cells-across must be >= 1")
        mesh = _bar_with_cells_across(cells_across)
    else:
        mesh = default_bar()
    return anchored_bar(mesh)


def cmd_demo(args) -> int:
    if args.statics:
        return _statics_demo(args)
    if args.scene is not None:
        return _scene_demo(args)
    if args.cells_across is not None and args.mesh is not None:
        raise UsageError("--mesh and --cells-across are exclusive")
    if args.cells_across is not None and args.cells_across < 1:
        raise UsageError("--cells-across must be >= 1")
    if args.method not in ("gauss_newton", "lbfgs", "bfgs", "ipopt"):
        raise UsageError(f"unknown --method {args.method!r}")
    check_output_file(args.plot, "--plot")
    check_output_file(args.export, "--export")
    import numpy as np

    from . import control, scenes
    from .mesh import load_mesh

    mesh = load_mesh(args.mesh) if args.mesh else (_bar_with_cells_across(args.cells_across) if args.cells_across else None)
    t_setup = time.perf_counter()
    scene = scenes.yumi_bar(mesh=mesh)
    setup = time.perf_counter() - t_setup
    centre = scene.centerline_target()
    centre.set_curve(scenes.s_curve(centre))
    objective = scene.objective(centre)
    print("pliant demo: YuMi bends the 320 mm foam bar toward an S-shaped centre-line (the paper's Fig. 5)",
          flush=True)
    print(f"  scene             {scene.mesh.num_nodes} nodes, {scene.mesh.num_tets} tetrahedra, "
          f"{len(scene.core.grip_nodes)} gripped nodes, 14 joints ({setup * 1e3:.0f} ms to set up)")
    print(f"  target            {centre.num_stations} centre-line stations, S of "
          f"{scenes.S_AMPLITUDE * 1e3:.0f} mm amplitude; optimizer {args.method}", flush=True)
    r = control.minimize(scene, objective, scene.theta0, method=args.method, max_iterations=args.max_iterations)
    report = scene.validate()
    print(f"  status            {r.status.name}{' (' + r.message + ')' if r.message else ''}")
    print(f"  iterations        {r.iterations} ({r.statics_solves} statics solves)")
    print(f"  mean error        {r.history[0].error * 1e3:.2f} mm -> {r.mean_error_mm:.3f} mm")
    print(f"  time              {r.wall_time * 1e3:.0f} ms ({control.time_to_1_percent(r) * 1e3:.0f} ms "
          "to within 1% of the final error)")
    print(f"  check             {report}")
    print("  joint angles (deg)")
    deg = np.degrees(r.theta)
    for arm, sl in (("left", slice(0, 7)), ("right", slice(7, 14))):
        names = [n.replace("yumi_joint_", "").replace("_l", "").replace("_r", "") for n in scene.robot.joint_names[sl]]
        print(f"    {arm:5s} " + "  ".join(f"j{n}={v:7.2f}" for n, v in zip(names, deg[sl])))
    plot = args.plot
    if plot:
        with writing("--plot", plot):
            _convergence_plot(r, plot)
        print(f"  plot              {plot}")
    if args.export:
        with writing("--export", args.export):
            scene.export(args.export, objective)
        print(f"  exported          {args.export}")
    return EXIT_OK if r.status.name == "CONVERGED" else EXIT_FAILED


def _scene_demo(args) -> int:
    """``pliant demo --scene FILE``: any object from a scene file, its middle lifted by 2 cm."""
    if args.mesh or args.cells_across is not None:
        raise UsageError("--mesh and --cells-across are for the default bar; the scene file names its mesh")
    if args.method not in ("gauss_newton", "lbfgs", "bfgs", "ipopt"):
        raise UsageError(f"unknown --method {args.method!r}")
    check_output_file(args.export, "--export")
    from . import control
    from .scenes import load_scene

    t0 = time.perf_counter()
    scene = load_scene(args.scene)
    setup = time.perf_counter() - t0
    grips = ", ".join(f"{name} {count} nodes" for name, count in scene.info["grips"].items())
    print(f"pliant demo: {scene.name} from {args.scene}")
    print(f"  scene             {scene.mesh.num_nodes} nodes, {scene.mesh.num_tets} tetrahedra, grips: {grips}; "
          f"solved at theta0 in {setup * 1e3:.0f} ms")
    print(f"  at rest           {scene.validate()}")
    node = scene.nearest_node(scene.positions.mean(axis=0))
    target = scene.positions[node] + [0.0, 0.0, 0.02]
    objective = scene.objective(scene.node_targets([node], [target]))
    r = control.minimize(scene, objective, scene.theta0, method=args.method, max_iterations=args.max_iterations)
    print(f"  target            node {node} (nearest the middle) 20 mm up; optimizer {args.method}")
    print(f"  status            {r.status.name}{' (' + r.message + ')' if r.message else ''}")
    print(f"  iterations        {r.iterations} ({r.statics_solves} statics solves), {r.wall_time * 1e3:.0f} ms")
    print(f"  mean error        {r.history[0].error * 1e3:.2f} mm -> {r.mean_error_mm:.3f} mm")
    print(f"  check             {scene.validate()}")
    if args.export:
        with writing("--export", args.export):
            scene.export(args.export, objective)
        print(f"  exported          {args.export}")
    return EXIT_OK if r.status.name == "CONVERGED" else EXIT_FAILED


def _convergence_plot(result, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [h.time for h in result.history]
    e = [h.error * 1e3 for h in result.history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t, e, "o-", ms=3)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean centre-line error (mm)")
    ax.set_yscale("log")
    ax.set_title("pliant demo: convergence toward the S-curve")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _statics_demo(args) -> int:
    check_output_file(args.export, "--export")
    body = _statics_bar(args.mesh, args.cells_across)
    mesh = body.mesh
    t0 = time.perf_counter()
    s = body.solve()
    wall = time.perf_counter() - t0
    print("pliant demo: elastic bar under gravity, held at both ends by anchor springs")
    print(f"  mesh              {mesh.num_nodes} nodes, {mesh.num_tets} tetrahedra")
    print(f"  material          E = {body.material.youngs_modulus:g} Pa, nu = {body.material.poisson_ratio:g}, "
          f"rho = {body.material.density:g} kg/m^3, weight {body.weight * 1e3:.3f} mN")
    print(f"  anchors           {sum(len(a.nodes) for a in body.anchors)} nodes, "
          f"K = {body.anchors[0].stiffness:.4g} N/m")
    print(f"  status            {s.status.name}")
    print(f"  Newton iterations {s.iterations}")
    print(f"  residual          {s.residual:.3e} N (tolerance {s.tolerance:.3e} N)")
    print(f"  max sag           {body.max_sag() * 1e3:.3f} mm")
    print(f"  time              {wall * 1e3:.2f} ms")
    if s.message:
        print(f"  message           {s.message}")
    if args.export:
        with writing("--export", args.export):
            body.export(args.export)
        print(f"  exported          {args.export}")
    return EXIT_OK if s.converged else EXIT_FAILED


def cmd_pose(args) -> int:
    from . import sequence

    _positive_finite(args.time_scale, "--time-scale")
    seq = sequence.load_sequence(args.sequence)
    if args.stream is not None and args.time_scale != 1:
        raise UsageError("--stream runs the session in real time: leave --time-scale at 1")
    out = args.out or f"{seq.name}-results"
    check_output_folder(out, "--out")
    made_out = not Path(out).exists()
    print(f"pliant pose: {seq.name} ({len(seq.steps)} steps, {seq.duration:g} s of session"
          f"{f', run {1 / args.time_scale:g}x faster' if args.time_scale != 1 else ''}) -> {out}/", flush=True)
    last = [-1.0]

    def progress(t, total, err):
        if t - last[0] >= 1.0 or t >= total:
            last[0] = t
            e = "-" if err != err else f"{err * 1e3:.2f} mm"
            print(f"  t = {t:5.1f} s   error {e}", flush=True)

    try:
        r = sequence.run_sequence(seq, out, time_scale=args.time_scale, progress=progress, stream=args.stream)
    except BaseException:
        if made_out and Path(out).is_dir() and not any(Path(out).iterdir()):
            Path(out).rmdir()  # a failed run leaves no empty results folder behind
        raise
    e = "-" if r.final_error != r.final_error else f"{r.final_error * 1e3:.3f} mm"
    print(f"  final: {r.final_status}, error {e}, peak joint speed {r.peak_speed_ratio():.2f} of its limit")
    if r.streamed:
        worst = max(a["max_step_ratio"] for a in r.streamed.values())
        bad = sum(a["step_violations"] + a["limit_violations"] for a in r.streamed.values())
        print(f"  streamed: the simulated controller's largest step {worst:.3f} of one cycle's allowed motion, "
              f"{bad} violations")
    print(f"  wrote joints.csv, error.csv, final.npz, final.vtu, error.png, joints.png in {out}/")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from . import sweep

    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers sizes the local cluster; with --scheduler the cluster has its own workers")
    workers = 2 if args.workers is None else args.workers
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    study = sweep.load_study(args.study)
    prefix = args.out or f"{study.name}-sweep"
    for suffix in (".csv", ".parquet", ".png"):
        check_output_file(prefix + suffix, "--out")
    where = args.scheduler or f"a local cluster of {workers} worker{'s' if workers > 1 else ''}"
    print(f"pliant sweep: {study.name}, {len(study.tasks)} tasks ({study.sampling}"
          f"{f', seed {study.seed}' if study.seed is not None else ''}; varied: {', '.join(study.varied) or 'nothing'})"
          f" on {where} -> {prefix}.csv", flush=True)
    bar = _ProgressBar(len(study.tasks), sys.stderr)
    try:
        with writing("--out", prefix):
            result = sweep.run_study(study, out=prefix, workers=workers, scheduler=args.scheduler,
                                     progress=bar.update, plot=not args.no_plot)
    except sweep.StudyInterrupted as stop:
        bar.finish()
        r = stop.result
        print(f"pliant sweep: interrupted; the unfinished tasks were cancelled; {len(r.rows)} of "
              f"{len(study.tasks)} rows in {prefix}.csv", flush=True)
        return 130
    bar.finish()
    statuses: dict = {}
    for row in result.rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    print(f"  {len(result.rows)} rows: " + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items())))
    print(f"  {result.wall_s:.1f} s, {result.scenes_per_second:.2f} scenes/s, task CPU "
          f"{sum(r['cpu_s'] for r in result.rows if r['cpu_s'] == r['cpu_s']):.1f} s")
    for row in result.failed[:5]:
        print(f"  task {row['task']} failed: {row['message']}")
    print(f"  wrote {', '.join(str(p) for p in result.files.values())}")
    return EXIT_FAILED if result.failed else EXIT_OK


class _ProgressBar:
    """A study's progress: one line redrawn on a terminal, a line per row otherwise (a log)."""

    def __init__(self, total: int, stream):
        self.total, self.stream, self.failed = total, stream, 0
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()

    def update(self, row, done: int, total: int) -> None:
        self.failed += row["status"] == "error"
        elapsed = time.perf_counter() - self.t0
        if self.tty:
            filled = int(30 * done / total)
            self.stream.write(f"\r  [{'#' * filled}{'.' * (30 - filled)}] {done}/{total}  {self.failed} failed  "
                              f"{elapsed:.0f} s")
        else:
            err = row["final_error_mm"]
            what = row["message"] if row["status"] == "error" else f"{row['status']}, {err:.3f} mm"
            self.stream.write(f"  {done}/{total} task {row['task']}: {what} ({elapsed:.1f} s)\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def cmd_gui(args) -> int:
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be in [0, 65535], got {args.port}")
    if args.duration is not None:
        _positive_finite(args.duration, "--duration")
    _check_host(args.host, args.port)
    if args.method not in ("gauss_newton", "lbfgs", "bfgs"):
        raise UsageError(f"unknown --method {args.method!r} for the GUI: gauss_newton, lbfgs or bfgs "
                         "(Ipopt runs whole solves, not the GUI's continuous steps)")
    from . import scenes
    from .mesh import load_mesh

    if args.urdf is None and (args.grasp_links or args.spheres or args.theta0):
        raise UsageError("--grasp-links, --spheres and --theta0 go with --urdf")
    if args.scene not in ("bar", "frame"):
        _check_scene_file("--scene", args.scene)
        if args.urdf is not None or args.mesh:
            raise UsageError("a scene file names its robot and mesh: --urdf and --mesh go with --scene bar")
        scene = scenes.load_scene(args.scene)
    elif args.urdf is not None:
        if args.scene != "bar":
            raise UsageError("--urdf makes a bar scene: the bar held between the --grasp-links")
        if not args.grasp_links:
            raise UsageError("--urdf needs --grasp-links LEFT RIGHT: the two links that hold the bar")
        from .robots import Robot

        robot = Robot.from_urdf(args.urdf, args.spheres)
        theta0 = None
        if args.theta0:
            import numpy as np

            try:
                theta0 = np.radians([float(v) for v in args.theta0.split(",")])
            except ValueError:
                raise UsageError(f"--theta0 must be comma-separated degrees, got {args.theta0!r}") from None
        scene = scenes.robot_bar(robot, args.grasp_links, theta0=theta0,
                                 mesh=load_mesh(args.mesh) if args.mesh else None, name=Path(args.urdf).stem)
    elif args.scene == "frame":
        if args.mesh:
            raise UsageError("--mesh is for the bar scene")
        scene = scenes.yumi_frame()
    else:
        scene = scenes.yumi_bar(mesh=load_mesh(args.mesh) if args.mesh else None)
    try:
        from .gui import GuiApp

        app = GuiApp(scene, host=args.host, port=args.port, method=args.method, lighting=args.lighting)
    except RuntimeError as err:
        print(f"pliant: error: {err}", file=sys.stderr)
        return EXIT_FAILED
    print(f"pliant gui: {scene.name} ({scene.mesh.num_nodes} nodes, {scene.mesh.num_tets} tets), "
          f"optimizer {args.method}", flush=True)
    try:  # from the line that says so on, Ctrl-C stops cleanly
        print(f"pliant gui: open {app.url} in a browser" + ("" if args.duration else "; Ctrl-C stops"), flush=True)
        app.serve(duration=args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        # serve() closes the app, but a Ctrl-C can come before serve() is entered: then nothing
        # else would stop the server and the controller, and the process would not end
        app.close()
    print("pliant gui: stopped", flush=True)
    return EXIT_OK


def _check_host(host: str, port: int) -> None:
    """The GUI's address must resolve to one of this machine's interfaces: checked before the
    server starts, which would otherwise retry an impossible address forever."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as err:
        raise UsageError(f"--host {host!r} is not an address this machine can serve on: {err}") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((address[0], 0))
        except OSError as err:
            raise UsageError(f"--host {host!r} ({address[0]}) is not an address of this machine: {err.strerror}") from None


def _check_scene_file(option: str, value: str) -> None:
    """A --scene that is not bar or frame must name an existing scene file (.yaml)."""
    if not value.lower().endswith((".yaml", ".yml")):
        raise UsageError(f"{option} must be bar, frame or a scene file (.yaml), got {value!r}")
    if not Path(value).is_file():
        raise UsageError(f"{option} {value}: no such scene file")


def _scene_for(option: str, value: str):
    """bar, frame or a scene file (.yaml), as ``--scene`` takes them."""
    from . import scenes

    if value == "bar":
        return scenes.yumi_bar()
    if value == "frame":
        return scenes.yumi_frame()
    _check_scene_file(option, value)
    return scenes.load_scene(value)


def _initial_values(text: str | None) -> dict:
    """--initial E=40e3,nu=0.3 as a dict."""
    out = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = float("nan")
        if not sep or not math.isfinite(number):
            raise UsageError(f"--initial takes NAME=VALUE pairs separated by commas (SI units), got {item.strip()!r}")
        out[name.strip()] = number
    return out


def cmd_calibrate(args) -> int:
    import warnings

    from . import calibrate

    if not Path(args.observations).is_file():
        raise UsageError(f"{args.observations}: no such observation file")
    out = args.out or f"{Path(args.observations).stem}-fitted.yaml"
    if not out.lower().endswith((".yaml", ".yml")):
        raise UsageError(f"--out must name a .yaml scene file, got {out!r}")
    check_output_file(out, "--out")
    initial = _initial_values(args.initial)
    scene = _scene_for("--scene", args.scene)
    obs = calibrate.read_observations(args.observations, scene)
    calibrate.parameter_selection(scene.core, args.fit)  # a bad --fit is reported before any work
    print(f"pliant calibrate: {scene.name}, {obs.count} observations of "
          f"{len({m for p in obs.poses for m in p.markers})} markers at {len(obs.poses)} poses from "
          f"{args.observations}; fitting {args.fit}", flush=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", calibrate.CalibrationWarning)
        result = calibrate.calibrate(scene, obs, fit=args.fit, initial=initial, max_iterations=args.max_iterations)
    print(result.summary())
    if args.residuals:
        for (pose, marker), d, line in zip(result.observation_labels, result.residuals_mm,
                                           [ln for p in obs.poses for ln in p.lines]):
            print(f"  line {line:5d}  {pose:>12s} {marker:>10s}  {d:8.3f} mm")
    for w in caught:
        print(f"pliant calibrate: warning: {w.message}", file=sys.stderr)
    with writing("--out", out):
        calibrate.write_fitted_scene(out, scene, result, source=args.observations)
    print(f"  wrote             {out} (pliant gui --scene {out}; a sequence's scene: {out})")
    return EXIT_OK if result.converged else EXIT_FAILED


def cmd_bench(args) -> int:
    from . import bench

    check_output_file(args.csv, "--csv")
    return bench.main(args)


def cmd_stream(args) -> int:
    from .stream import commands

    return commands.main(args)


def cmd_mesh(args) -> int:
    from . import meshgen

    if args.out:
        check_output_folder(args.out, "--out")

    return meshgen.main(args)


def cmd_tetrahedralize(args) -> int:
    from .mesh import save_mesh
    from .tetrahedralize import parse_size, tetrahedralize

    size = parse_size(args.size)
    out = Path(args.out) if args.out else Path(args.surface).with_suffix(".msh")
    if out.suffix.lower() not in (".msh", ".vtu", ".mesh"):
        raise UsageError(f"--out must end in .msh, .vtu or .mesh, got {out}")
    check_output_file(str(out), "--out")
    if not Path(args.surface).is_file():
        raise UsageError(f"{args.surface}: no such surface file")
    mesh, quality = tetrahedralize(args.surface, size, remesh_surface=not args.keep_surface)
    save_mesh(out, mesh)
    print(f"{out}: {quality}")
    return EXIT_OK


def cmd_robot_spheres(args) -> int:
    from . import sphere_fitting

    if not 0.0 < args.coverage <= 1.0:
        raise UsageError(f"--coverage must be in (0, 1], got {args.coverage}")
    if args.tolerance < 0.0 or args.overshoot <= 0.0:
        raise UsageError("--tolerance must be >= 0 and --overshoot > 0 (metres)")
    print(f"pliant robot spheres: fitting {args.geometry} geometry of {args.urdf}", flush=True)

    def report(lf):
        print(f"  {lf.link:24s} {lf.fit.count:4d} spheres  coverage {100 * lf.fit.coverage:6.2f} %  "
              f"overshoot {1000 * lf.fit.max_overshoot:5.2f} mm", flush=True)

    fit = sphere_fitting.fit_robot_spheres(args.urdf, geometry=args.geometry, coverage=args.coverage,
                                           coverage_tolerance=args.tolerance, max_overshoot=args.overshoot,
                                           progress=report)
    header = Path(args.header).read_text() if args.header else f"fitted to the {args.geometry} geometry of {Path(args.urdf).name}"
    names = set(fit.links[i].link for i in range(len(fit.links)))
    for a, b in args.ignore or []:
        if a not in names or b not in names:
            raise UsageError(f"--ignore {a} {b}: both links need spheres (links with spheres: {', '.join(sorted(names))})")
    fit.write(args.out, header=header, ignore=[tuple(p) for p in args.ignore or []])
    short = [lf.link for lf in fit.links if lf.fit.coverage < args.coverage]
    print(f"pliant robot spheres: {fit.count} spheres on {len(fit.links)} links written to {args.out}", flush=True)
    if short:
        print(f"pliant robot spheres: coverage below {100 * args.coverage:g} % on: {', '.join(short)}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="pliant", description="Interactive robotic shaping of elastic objects.")
    p.add_argument("--version", action="version", version=f"pliant {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    d = sub.add_parser("demo", help="the default YuMi + bar scene bent toward an S-curve; prints a summary",
                       description="The default scene (YuMi holding the 320 mm foam bar) and the paper's Fig. 5 "
                                   "S-curve centre-line target: optimize the joint angles to convergence, print "
                                   "the error, the joint angles and the time, and plot the convergence. With "
                                   "--statics: only the bar under gravity held at both ends by anchor springs.")
    d.add_argument("--export", metavar="PATH", help="write the solved state (.npz or .vtu by suffix)")
    d.add_argument("--plot", metavar="PATH", default="pliant-demo-convergence.png",
                   help="convergence plot PNG (default: %(default)s; '' for none)")
    d.add_argument("--method", default="gauss_newton", help="gauss_newton (default), lbfgs, bfgs or ipopt")
    d.add_argument("--max-iterations", type=int, default=100, metavar="N")
    d.add_argument("--statics", action="store_true", help="the statics-only demo (bar under gravity)")
    d.add_argument("--mesh", metavar="PATH", help="use this bar mesh (.msh, .vtu, .mesh) instead")
    d.add_argument("--cells-across", type=int, metavar="N", help="generate a bar with N cells across")
    d.add_argument("--scene", metavar="FILE",
                   help="a scene file (any object and robot, see pliant.scene_file): its middle node lifted 2 cm")
    d.set_defaults(func=cmd_demo)

    ps = sub.add_parser("pose", help="run a posing sequence (YAML) and write its results folder",
                        description="Run a YAML posing sequence (see pliant.sequence for the format) with the "
                                    "interactive controller; write joint trajectory and error CSVs, the final "
                                    "state and plots. Shipped examples: meshes/sequences/*.yaml.")
    ps.add_argument("sequence", help="the sequence file (.yaml)")
    ps.add_argument("--out", metavar="DIR", help="results folder (default: <name>-results)")
    ps.add_argument("--time-scale", type=float, default=1.0, metavar="S",
                    help="run the session's clock S times real time (0.5 = twice as fast)")
    ps.add_argument("--stream", metavar="TARGET",
                    help="also stream the joint angles: 'sim' (pliant's simulated controller) or the "
                         "controller's IP address (a real YuMi in EGM joint mode)")
    ps.set_defaults(func=cmd_pose)

    sw = sub.add_parser("sweep", help="a batch study (YAML) on Dask: a grid or random sample of tasks, one table",
                        description="Run a study (see pliant.sweep for the format; examples in meshes/studies/): "
                                    "a grid or random sample over material values, meshes, targets, sequences "
                                    "and optimizer options, each point a task on dask.distributed. Writes "
                                    "PREFIX.csv (a row added as each task ends), PREFIX.parquet and the summary "
                                    "plot PREFIX.png. A failing task's error is in its row; Ctrl-C cancels and "
                                    "keeps the rows done. Exit code 1 when a task failed.")
    sw.add_argument("study", help="the study file (.yaml)")
    sw.add_argument("--workers", type=int, metavar="N",
                    help="worker processes of the local cluster, one thread each (default: 2)")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help="run on this existing Dask cluster instead (its workers need this pliant installed "
                         "and the study's files at the same paths)")
    sw.add_argument("--out", metavar="PREFIX", help="output prefix (default: <name>-sweep)")
    sw.add_argument("--no-plot", action="store_true", help="write no summary plot")
    sw.set_defaults(func=cmd_sweep)

    g = sub.add_parser("gui", help="the browser GUI: drag the object, the robot follows",
                       description="Serve pliant's browser GUI (viser) for the default YuMi scene: drag a point "
                                   "of the object (or click it and drag its handle) to set targets, or drag "
                                   "the centre-line curve; the optimizer runs continuously and can stream "
                                   "to the simulated or real YuMi. Bound to 127.0.0.1 unless --host says "
                                   "otherwise.")
    g.add_argument("--scene", default="bar", metavar="bar|frame|FILE",
                   help="bar (default), frame, or a scene file (YAML: any object, see pliant.scene_file)")
    g.add_argument("--mesh", metavar="PATH", help="a bar mesh (.msh, .vtu, .mesh) instead of the default")
    g.add_argument("--urdf", metavar="FILE", help="another robot: a URDF file (its mesh visuals are drawn; "
                                                   "package:// found as for `pliant robot spheres`)")
    g.add_argument("--grasp-links", nargs=2, metavar=("LEFT", "RIGHT"), help="with --urdf: the links holding the bar")
    g.add_argument("--spheres", metavar="FILE", help="with --urdf: its collision-sphere file (default: no "
                                                     "collision or clearance barriers)")
    g.add_argument("--theta0", metavar="DEG,...", help="with --urdf: the joint angles (degrees, in the URDF's "
                                                       "coordinate order) where the bar is gripped")
    g.add_argument("--host", default="127.0.0.1", help="address to serve on (default: %(default)s; "
                                                         "0.0.0.0 exposes the GUI to the network)")
    g.add_argument("--port", type=int, default=8080, help="port (default: %(default)s; the next free one "
                                                          "if taken; 0 picks any)")
    g.add_argument("--method", default="gauss_newton", help="optimizer: gauss_newton (default), lbfgs or bfgs")
    g.add_argument("--lighting", choices=("plain", "shadows", "environment"), default="plain",
                   help="plain (default): quick in any browser; shadows: on the ground; environment: viser's "
                        "image-based lighting with shadows (both slow where the browser has no GPU)")
    g.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: run until Ctrl-C)")
    g.set_defaults(func=cmd_gui)

    c = sub.add_parser("calibrate", help="fit material and grip parameters to measured marker positions",
                       description="Fit the scene's parameters (E, nu, rho, grip stiffness, grip offsets) to "
                                   "measured marker positions at known joint configurations by Levenberg-Marquardt "
                                   "on the parameter sensitivities; print the fit, its standard deviations and "
                                   "residuals, warn about parameters the data cannot determine, and write the "
                                   "fitted scene as a scene file. The CSV format is in pliant.calibrate and the "
                                   "README; an example: meshes/observations/bar_three_poses.csv.")
    c.add_argument("observations", metavar="OBSERVATIONS.csv", help="the observation file")
    c.add_argument("--scene", default="bar", metavar="bar|frame|FILE",
                   help="bar (default), frame, or a scene file (YAML): the model to fit")
    c.add_argument("--fit", default="E", metavar="NAMES",
                   help="comma-separated: E, nu, rho (E_<region>, ... for an object of several materials), "
                        "grip_stiffness, grip_offset_<grip> (3 components) or grip_offset_<grip>_x (one); "
                        "default %(default)s")
    c.add_argument("--initial", metavar="NAME=VALUE,...", help="starting values (SI) instead of the scene's")
    c.add_argument("--out", metavar="FILE.yaml", help="the fitted scene file (default: OBSERVATIONS-fitted.yaml)")
    c.add_argument("--max-iterations", type=int, default=50, metavar="N")
    c.add_argument("--residuals", action="store_true", help="print every observation's residual (mm)")
    c.set_defaults(func=cmd_calibrate)

    b = sub.add_parser("bench", help="run the benchmarks and print the table",
                       description="Benchmarks; numbers go to stdout and, with --csv, to a CSV file.")
    from . import bench

    bench.add_arguments(b)
    b.set_defaults(func=cmd_bench)

    m = sub.add_parser("mesh", help="regenerate pliant's shipped meshes",
                       description="Regenerate the meshes in meshes/ with pliant's own generators.")
    from . import meshgen

    meshgen.add_arguments(m)
    m.set_defaults(func=cmd_mesh)
    msub = m.add_subparsers(dest="mesh_command", metavar="ACTION")
    tz = msub.add_parser("tetrahedralize", help="fill a closed surface (STL, OBJ, PLY, ...) with tetrahedra",
                         description="Fill a closed surface with tetrahedra through Gmsh (pip install gmsh) and "
                                     "print the mesh's quality (element count, smallest dihedral angle, volume "
                                     "against the enclosed volume). An open, non-manifold or degenerate surface is "
                                     "refused with what is wrong.")
    tz.add_argument("surface", metavar="SURFACE", help="the surface file, in metres")
    tz.add_argument("--size", required=True, metavar="LENGTH", help="element size: 5mm, 0.5cm or 0.005 (m)")
    tz.add_argument("--out", metavar="PATH", help="output mesh (.msh, .vtu, .mesh; default SURFACE with .msh)")
    tz.add_argument("--keep-surface", action="store_true",
                    help="keep the surface's own triangles instead of remeshing it at --size")
    tz.set_defaults(func=cmd_tetrahedralize)

    rb = sub.add_parser("robot", help="robot descriptions: fit collision spheres to a URDF's link meshes",
                        description="Tools for robot descriptions.")
    rsub = rb.add_subparsers(dest="robot_command", metavar="ACTION")
    rsub.required = True
    sp = rsub.add_parser("spheres", help="fit collision spheres to every link's meshes",
                         description="Fit spheres to each link's collision meshes (or visual ones) so that at "
                                     "least --coverage of every link's surface lies within --tolerance of its "
                                     "spheres and no sphere reaches more than --overshoot beyond the surface, "
                                     "with as few spheres as a greedy cover finds; write pliant's sphere file. "
                                     "package:// paths are searched in ROS_PACKAGE_PATH, PLIANT_PACKAGE_PATH "
                                     "and the URDF's folders upward. Exit code 1 when a link falls short.")
    sp.add_argument("urdf", help="the URDF file")
    sp.add_argument("--out", required=True, metavar="FILE", help="the sphere file to write")
    sp.add_argument("--geometry", choices=("collision", "visual"), default="collision",
                    help="fit to collision (default) or visual shapes; either falls back to the other")
    sp.add_argument("--coverage", type=float, default=0.99, help="fraction of each link's surface (default 0.99)")
    sp.add_argument("--tolerance", type=float, default=0.005, metavar="M",
                    help="covered = within this of a sphere (m, default 0.005)")
    sp.add_argument("--overshoot", type=float, default=0.010, metavar="M",
                    help="largest reach of a sphere beyond the surface (m, default 0.010)")
    sp.add_argument("--ignore", nargs=2, action="append", metavar=("LINK_A", "LINK_B"),
                    help="write an 'ignore LINK_A LINK_B' line (repeatable): never check those two links")
    sp.add_argument("--header", metavar="FILE", help="text for the file's comment header (default: one line)")
    sp.set_defaults(func=cmd_robot_spheres)

    st = sub.add_parser("stream", help="stream joint targets to the YuMi over EGM (run, sim)",
                        description="Stream joint targets to the YuMi over ABB EGM (run), or simulate the "
                                    "controller side (sim).")
    from .stream import commands as stream_commands

    stream_commands.add_arguments(st)
    st.set_defaults(func=cmd_stream)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    export = getattr(args, "export", None)
    if export and Path(export).suffix.lower() not in (".npz", ".vtu"):
        parser.exit(EXIT_USAGE, f"pliant: error: --export needs a .npz or .vtu path, got {export!r}\n")
    # The one place exceptions become exit codes: bad input -> 2, a computation that could not be
    # done -> 1, each in one line on stderr. PLIANT_TRACEBACK=1 re-raises, for bug reports.
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except (UsageError, ValueError, OSError) as err:
        if os.environ.get("PLIANT_TRACEBACK"):
            raise
        parser.exit(EXIT_USAGE, f"pliant: error: {err}\n")
    except (MemoryError, RuntimeError) as err:
        if os.environ.get("PLIANT_TRACEBACK"):
            raise
        what = "not enough memory" if isinstance(err, MemoryError) else str(err)
        parser.exit(EXIT_FAILED, f"pliant: error: {what or type(err).__name__}\n")


if __name__ == "__main__":
    sys.exit(main())
