"""The browser GUI (viser): the robot and the elastic object drawn live from the interactive
controller, with handles to pose the object.

Interaction (the paper's Sec. IV): drag a point of the object to pull it toward where you drop
it (an orange handle and arrow show the target), or click a point to pin a handle there and drag
the handle; in centre-line mode drag the orange curve's control points. Every callback only
stages edits (see :class:`ShapingSession`); a refresh thread redraws at ``rate`` Hz from the
controller's latest published state, so the page never waits on a solve.
"""

from __future__ import annotations

import atexit
import threading
import time
from typing import Callable

import numpy as np

from .. import control, robots
from .geometry import wxyz_from_matrix
from .grips import GripEditor
from .plot import render_error_trace
from .session import ShapingSession
from .streaming import StreamLink

ORANGE = (255, 140, 0)
RED = (220, 30, 30)
BAR_BLUE = (90, 170, 230)
CURRENT_LINE = (40, 90, 200)
MODE_LABELS = {"nodes": "Node targets", "centerline": "Centre-line"}
#: the interactive controller's optimizers (Ipopt runs whole solves, not steps: not offered here)
METHOD_LABELS = {"gauss_newton": "Levenberg-Marquardt", "lbfgs": "L-BFGS", "bfgs": "BFGS"}
STREAM_LABELS = {"sim": "Simulated controller", "robot": "Real YuMi"}
#: how the page is lit: "plain" (the default) a hemisphere light over viser's default lights;
#: "shadows" the same, and the robot and object cast shadows on the ground; "environment" viser's
#: own look, image-based lighting (an HDR environment map) with shadows. Where the browser renders
#: in software (no GPU: the page warns "Software WebGL rendering detected") a 1200 x 900 frame
#: took 32 ms plain, 420 ms with shadows and 750 ms with the environment map, which also took
#: about 25 s to prepare before the first frame; on a GPU all three are quick
LIGHTING = ("plain", "shadows", "environment")
#: the stability threshold offered when the barrier is first turned on (1/s^2): about 40 % of the
#: default bar's margin at rest, well above buckling
DEFAULT_STABILITY_THRESHOLD = 3000.0


def _require_viser():
    try:
        import viser
    except ImportError as err:  # setup installs it; a bare pip install of pliant may not have
        raise RuntimeError("the GUI needs viser: .venv/bin/pip install viser") from err
    return viser


def _rgb(rgba) -> tuple[int, int, int]:
    c = np.clip(np.asarray(rgba, dtype=np.float64)[:3], 0.0, 1.0)
    return tuple(int(round(v * 255)) for v in c)


class GuiApp:
    """A viser server showing one scene and editing its targets.

    >>> app = GuiApp(pliant.scenes.yumi_bar(), port=8080)   # open http://127.0.0.1:8080
    >>> app.serve()                                          # until Ctrl-C

    ``lighting``: "plain" (default), "shadows" or "environment" (see :data:`LIGHTING`).
    """

    def __init__(self, scene, host: str = "127.0.0.1", port: int = 8080, method: str = "gauss_newton",
                 rate: float = 20.0, verbose: bool = False, lighting: str = "plain") -> None:
        viser = _require_viser()
        if lighting not in LIGHTING:
            raise ValueError(f"lighting must be one of {', '.join(LIGHTING)}, got {lighting!r}")
        self.lighting = lighting
        self.scene = scene
        self.session = ShapingSession(scene, method=method)
        self.grips = GripEditor(scene)  #: the grip regions picked in the Grips tab
        self._grip_box_handles: dict[str, object] = {}
        # the streamer's generator steps the same profile within the same limits toward the
        # controller's goal, so the arm moves along the published path
        self.stream = StreamLink(lambda: self.session.state().goal, start_position=lambda: self.session.state().theta,
                                 joint_names=scene.robot.joint_names)
        # the refresh thread's own FK workspace; the source locates the URDF's mesh files
        self._robot = robots.Robot(scene.robot.model, source=scene.robot.source)
        self._period = 1.0 / float(rate)
        self._stop = threading.Event()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._plot_thread: threading.Thread | None = None
        self._message = ""
        self._rest_margin: float | None = None  # the stability margin first shown, for "close to buckling"
        self._selected: int | None = None
        self._drag: tuple[int, np.ndarray] | None = None  # (node, offset from grab point to target)
        self._cp_drag: tuple[int, np.ndarray] | None = None
        self._typing: tuple[int, float] | None = None  # (node, time) of the last typed target edit
        self._shown_target: tuple[int, np.ndarray] | None = None  # what the target field was last given
        self._target_handles: dict[int, object] = {}
        self._arrow_count = -1
        self._plotted = 0
        try:
            self.server = viser.ViserServer(host=host, port=int(port), label="pliant", verbose=verbose)
        except Exception:
            self.session.close()
            raise
        try:
            self._build_scene()
            self._build_panel()
            self.refresh()
        except Exception:
            self.close()
            raise

    # --- lifecycle ----------------------------------------------------------------------------
    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def start(self) -> "GuiApp":
        """Start redrawing in a background thread (serve() does this and blocks)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._repeat, args=(self._period, self.refresh, "display"),
                                            daemon=True, name="pliant-gui-refresh")
            self._thread.start()
            # its own thread: drawing the plot (about 0.1 s) must not stall the 3D view
            self._plot_thread = threading.Thread(target=self._repeat, args=(0.5, self.redraw_plot, "plot"),
                                                 daemon=True, name="pliant-gui-plot")
            self._plot_thread.start()
            # left open at exit, the app is closed before the interpreter goes down: its drawing
            # threads hold it, and a thread frozen at exit keeps the scene and controller alive
            atexit.register(self.close)
        return self

    def serve(self, duration: float | None = None) -> None:
        """Run until Ctrl-C (or ``duration`` seconds), then close."""
        t0 = time.monotonic()
        try:  # a Ctrl-C while starting closes too
            self.start()
            while duration is None or time.monotonic() - t0 < duration:
                time.sleep(0.1)
        finally:
            self.close()

    def close(self) -> None:
        """Stop streaming (the arms hold), the controller and the server; again, it does nothing."""
        atexit.unregister(self.close)
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for t in (self._thread, self._plot_thread):
            # a Ctrl-C inside start() can come between making a thread and starting it
            if t is not None and t.ident is not None and t is not threading.current_thread():
                t.join()
        try:
            self.stream.stop()
            self.session.close()
        finally:
            self.server.stop()

    def __enter__(self) -> "GuiApp":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _repeat(self, period: float, draw: Callable[[], None], what: str) -> None:
        while not self._stop.wait(period):
            try:
                draw()
            except Exception as err:  # keep drawing; say what went wrong
                self._message = f"{what} error: {err}"

    def redraw_plot(self) -> None:
        """Redraw the error plot if the trace grew since the last time."""
        times, errors, changes, count = self.session.trace.snapshot()
        if count == self._plotted:
            return
        self._plotted = count
        self._plot.image = render_error_trace(times, errors, changes)
        self.plot_updates += 1

    def _guard(self, fn: Callable, ordered: bool = False) -> Callable:
        """A viser callback that reports failures in the status line instead of dying silently.

        ``ordered`` callbacks (drags) run on viser's event loop, in the order the browser sent
        them (plain ones go to a thread pool, where a drag's updates could overtake each other);
        they only stage edits, so they never hold the loop up."""

        def report(err: Exception) -> None:
            self._message = str(err)
            self._status.content = self._status_text(self.session.state())

        if ordered:
            async def wrapped_async(event):
                try:
                    fn(event)
                except Exception as err:
                    report(err)

            return wrapped_async

        def wrapped(event):
            try:
                fn(event)
            except Exception as err:
                report(err)

        return wrapped

    # --- the 3D scene -------------------------------------------------------------------------
    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.set_up_direction("+z")
        if self.lighting != "environment":  # viser's default is its environment map
            sc.configure_environment_map(None)
            sc.add_light_hemisphere("/lights/hemisphere", sky_color=(255, 255, 255), ground_color=(150, 150, 150),
                                    intensity=2.0)
            sc.configure_default_lights(enabled=True, cast_shadow=self.lighting == "shadows")
        sc.add_grid("/ground", width=1.5, height=1.5, cell_size=0.1, position=(0.3, 0.0, 0.0))
        x = self.session.state().x
        centre = x.mean(axis=0)
        cam = self.server.initial_camera
        cam.look_at = tuple(centre - np.array([0.0, 0.0, 0.05]))
        cam.position = tuple(centre + np.array([0.5, -0.38, 0.25]))
        cam.up = (0.0, 0.0, 1.0)
        # robot: one frame per link carrying its visual shapes, or its collision shapes where a
        # visual mesh file is missing (descriptions often ship only the coarse collision meshes)
        self._link_frames: dict[int, object] = {}
        self._mesh_cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.drawn_meshes: list[str] = []  #: mesh files drawn, for tests and diagnostics
        for i, link in enumerate(self._robot.model.links):
            shapes = self._drawable(link)
            if not shapes:
                continue
            frame = sc.add_frame(f"/robot/{link.name}", show_axes=False)
            self._link_frames[i] = frame
            for k, (v, mesh) in enumerate(shapes):
                self._add_shape(f"/robot/{link.name}/visual_{k}", v, mesh)
        s = self.session.surface
        self._mesh = sc.add_mesh_simple("/object/surface", s.vertices(x), s.faces, color=BAR_BLUE,
                                        flat_shading=False, side="double")
        self._mesh_pickable = False
        self._set_mesh_pickable(True)
        self._gripped = sc.add_point_cloud("/object/gripped", x[self.session.gripped].astype(np.float32),
                                           colors=RED, point_size=0.004, point_shape="circle")
        self._targets_root = "/targets"
        self._arrows = None
        self._curve = None
        self._current_line = None
        self._cp_handles: list = []

    def _set_mesh_pickable(self, pickable: bool) -> None:
        """The object takes clicks and drags in node mode only: in centre-line mode the control
        points inside the (see-through) bar must get them."""
        if pickable == self._mesh_pickable:
            return
        if pickable:
            self._mesh.on_click(self._guard(self._on_mesh_click))
            self._mesh.on_drag(self._guard(self._on_mesh_drag, ordered=True))
        else:
            self._mesh.remove_click_callback("all")
            self._mesh.remove_drag_callback("all")
        self._mesh_pickable = pickable

    def _drawable(self, link) -> list:
        """(shape, mesh or None) pairs to draw for a link: its visuals, or its collision shapes
        when a visual's mesh file cannot be found or read."""
        for shapes in (link.visuals, link.collisions):
            out = []
            for v in shapes:
                if v.kind.name != "MESH":
                    out.append((v, None))
                    continue
                mesh = self._load_mesh(v)
                if mesh is None:
                    break
                out.append((v, mesh))
            else:
                if out:
                    return out
        return []

    def _load_mesh(self, v):
        """The (vertices, faces) of a MESH shape, scaled, or None when the file is missing."""
        from ..mesh import load_surface_mesh
        from ..mesh_paths import resolve_mesh_path

        try:
            path = str(resolve_mesh_path(v.mesh_path, self._robot.source))
        except FileNotFoundError:
            return None
        if path not in self._mesh_cache:
            try:
                m = load_surface_mesh(path)
            except ValueError:
                return None
            self._mesh_cache[path] = (np.asarray(m.vertices), np.asarray(m.faces))
        V, F = self._mesh_cache[path]
        self.drawn_meshes.append(path)
        return V * np.asarray(v.mesh_scale), F

    def _add_shape(self, name: str, v, mesh=None) -> None:
        sc = self.server.scene
        T = np.asarray(v.origin)
        pose = dict(wxyz=wxyz_from_matrix(T[:3, :3]), position=T[:3, 3])
        color = _rgb(v.rgba)
        size = np.asarray(v.size, dtype=np.float64)
        kind = v.kind.name
        if kind == "BOX":
            sc.add_box(name, dimensions=tuple(size), color=color, **pose)
        elif kind == "CYLINDER":
            sc.add_cylinder(name, radius=float(size[0]), height=float(size[2]), color=color, **pose)
        elif kind == "SPHERE":
            sc.add_icosphere(name, radius=float(size[0]), color=color, **pose)
        elif kind == "MESH" and mesh is not None:
            V, F = mesh
            sc.add_mesh_simple(name, V.astype(np.float32), F.astype(np.uint32), color=color, **pose)

    # --- the panel ----------------------------------------------------------------------------
    def _build_panel(self) -> None:
        gui = self.server.gui
        intro = ("**pliant** — drag a point of the object to pull it there, or click a point and drag its "
                 "orange handle.")
        if self.session.has_centerline:
            intro += " In centre-line mode drag the curve's points."
        gui.add_markdown(intro)
        self._status = gui.add_markdown(self._status_text(self.session.state()))
        # two tabs: editing, and the robot link; on one page they would not fit a 900 px high
        # window, and the streaming controls at the bottom were cut off
        tabs = gui.add_tab_group()
        with tabs.add_tab("Shape"):
            modes = [MODE_LABELS["nodes"]] + ([MODE_LABELS["centerline"]] if self.session.has_centerline else [])
            self._mode = gui.add_dropdown("Mode", modes, initial_value=MODE_LABELS[self.session.mode])
            self._mode.on_update(self._guard(self._on_mode))
            self._shown_mode = self.session.mode
            self._method = gui.add_dropdown("Optimizer", list(METHOD_LABELS.values()),
                                            initial_value=METHOD_LABELS[self.session.method])
            self._method.on_update(self._guard(self._on_method))
            threshold = self.session.stability_threshold
            self._stability_on = gui.add_checkbox("Keep stable", initial_value=threshold is not None,
                                                  hint="keep the stability margin above the value below")
            self._stability_on.on_update(self._guard(self._on_stability))
            self._stability_value = gui.add_number("Min. margin (1/s²)", initial_value=threshold or DEFAULT_STABILITY_THRESHOLD,
                                                   min=1.0, step=100.0, disabled=threshold is None)
            self._stability_value.on_update(self._guard(self._on_stability))
            self._edit = gui.add_button_group("Edit", ("Undo", "Redo", "Clear targets"))
            self._edit.on_click(self._guard(self._on_edit_button))
            with gui.add_folder("Selected target"):
                self._sel_text = gui.add_markdown("none: click the object")
                # one full-width field per coordinate: a shared row cut "-0.233" to "-0.23"; hidden
                # while nothing is selected, so they never show a target that is gone
                self._sel_fields = [gui.add_number(f"{c} (m)", 0.0, step=0.001, visible=False) for c in "xyz"]
                for f in self._sel_fields:
                    f.on_update(self._guard(self._on_selected_moved))
                self._sel_remove = gui.add_button("Remove target", visible=False)
                self._sel_remove.on_click(self._guard(self._on_remove_selected))
            gui.add_markdown("**Mean target error** (shaded: while you edit)")
            self._plot = gui.add_image(render_error_trace([], []), format="png")
            self.plot_updates = 0
        with tabs.add_tab("Grips"):
            gui.add_markdown("Pick what each gripper holds: a box in the gripper's frame at the start pose. "
                             "The nodes inside turn red. Save a scene file with these grips and load it with "
                             "`pliant gui --scene FILE`.")
            names = self.grips.names
            self._grip_name = gui.add_dropdown("Grip", names, initial_value=names[0])
            self._grip_name.on_update(self._guard(self._on_grip_chosen))
            # one full-width field per coordinate, as for the targets
            self._grip_fields = [gui.add_number(f"{what} {c} (mm)", 1.0, step=0.1, min=0.1 if what == "size" else None)
                                 for what in ("centre", "size") for c in "xyz"]
            for f in self._grip_fields:
                f.on_update(self._guard(self._on_grip_field))
            self._grip_boxes_on = gui.add_checkbox("Show the boxes", initial_value=False,
                                                   hint="draw each grip's box around its gripper")
            self._grip_text = gui.add_markdown(self._grip_summary())
            self._grip_file = gui.add_text("Scene file", initial_value=f"{self.scene.name}_grips.yaml")
            self._grip_save = gui.add_button("Save scene file")
            self._grip_save.on_click(self._guard(self._on_grip_save))
            self._showing_grip = False
            self._show_grip(names[0])
        with tabs.add_tab("Robot (EGM streaming)"):
            self._stream_to = gui.add_dropdown("Stream to", list(STREAM_LABELS.values()),
                                               initial_value=STREAM_LABELS["sim"])
            self._stream_address = gui.add_text("Controller IP", initial_value="192.168.125.1")
            # one button, labelled by what it does next
            self._stream_button = gui.add_button("Start streaming")
            self._stream_button.on_click(self._guard(self._on_stream_button))
            self._stream_status = gui.add_markdown("not streaming")

    def _stability_text(self, st) -> str:
        f = control.softest_frequency(st.stability_margin)
        if self._rest_margin is None and st.stability_margin > 0:
            self._rest_margin = st.stability_margin
        text = f"stability margin {st.stability_margin:.0f} 1/s² (softest mode {f:.1f} Hz)"
        threshold = self.session.stability_threshold
        if threshold is not None:
            text += f" · kept above {threshold:.0f}"
        if self._rest_margin and st.stability_margin < 0.1 * self._rest_margin:
            text += " · ⚠ close to buckling"
        if st.snap_throughs:
            text += (f" · ⚠ {st.snap_throughs} snap-through{'s' if st.snap_throughs > 1 else ''} "
                     f"(last {st.last_snap_size * 1e3:.0f} mm at t = {st.last_snap_time:.1f} s)")
        return text

    def _say(self, message: str) -> None:
        self._message = message

    def _materials_text(self, parameters) -> str:
        """E and nu of each material region, e.g. "E 30.00 kPa, ν 0.300" (named per region when several)."""
        materials = list(parameters.materials)
        names = list(self.scene.mesh.region_names) if len(materials) > 1 else [""]
        return "; ".join(f"{name + ' ' if name else ''}E {m.youngs_modulus / 1e3:.2f} kPa, ν {m.poisson_ratio:.3f}"
                         for name, m in zip(names, materials))

    def _status_text(self, st) -> str:
        err = "no target" if not np.isfinite(st.error) else f"{st.error * 1e3:.2f} mm"
        busy = "restarting the optimizer…" if self.session.switching else st.status_text
        lines = [f"error **{err}** · {busy} · {st.iterations} iterations, {st.statics_solves} solves",
                 self._stability_text(st)]
        if st.parameters_version:  # a closed loop (pliant.calibrate.ClosedLoop) corrected the model
            p = self.session.parameters
            lines.append(f"model corrected {st.parameters_version}× from observations"
                         + (": " + self._materials_text(p) if p is not None else ""))
        if st.parameters_error:
            lines.append(f"⚠ model update refused: {st.parameters_error}")
        link = self.stream.status()
        if link["active"]:  # the streaming tab may be hidden: say here that the robot is driven
            lines.append("streaming: " + ", ".join(f"{arm} {state}" for arm, state in link["arms"].items()))
        problem = self.session.error_message or self._message
        if problem:
            lines.append(f"⚠ {problem}")
        return "  \n".join(lines)

    # --- callbacks (viser's thread pool) ------------------------------------------------------
    def _on_mesh_click(self, event) -> None:
        if self.session.mode != "nodes":
            self._say("switch to node-target mode to pin points")
            return
        hit = self.session.pick(event.ray_origin, event.ray_direction)
        if hit is None:
            return
        node, _ = hit
        if node not in self.session.targets:
            self.session.add_target(node)
        self._select(node)
        self._message = ""

    def _on_mesh_drag(self, event) -> None:
        if event.phase == "start":
            if self.session.mode != "nodes":
                self._drag = None
                return
            x = self.session.state().x
            node = self.session.surface.nearest_node(x, event.start_position)
            targets = self.session.targets
            anchor = targets[node] if node in targets else x[node]
            self._drag = (node, np.asarray(anchor) - np.asarray(event.start_position))
            self.session.add_target(node, anchor)
            self._select(node)
        elif self._drag is not None:
            node, offset = self._drag
            self.session.move_target(node, np.asarray(event.end_position) + offset)
            if event.phase == "end":
                self._drag = None

    def _on_handle_drag(self, node: int, event) -> None:
        if event.phase == "start":
            self.session.begin_edit()
            self._drag = (node, self.session.targets[node] - np.asarray(event.start_position))
            self._select(node)
        elif self._drag is not None and self._drag[0] == node:
            self.session.move_target(node, np.asarray(event.end_position) + self._drag[1])
            if event.phase == "end":
                self._drag = None

    def _on_control_point_drag(self, index: int, event) -> None:
        if event.phase == "start":
            self.session.begin_edit()
            cp = self.session.control_points[index]
            self._cp_drag = (index, cp - np.asarray(event.start_position))
        elif self._cp_drag is not None and self._cp_drag[0] == index:
            self.session.move_control_point(index, np.asarray(event.end_position) + self._cp_drag[1])
            if event.phase == "end":
                self._cp_drag = None

    def _on_mode(self, event) -> None:
        if event.client is None:  # our own display update (undo, clear), not the user
            return
        mode = next(k for k, v in MODE_LABELS.items() if v == self._mode.value)
        self._shown_mode = mode  # what the user sees is what the session will be
        self.session.set_mode(mode)

    def _on_method(self, event) -> None:
        if event.client is None:
            return
        method = next(k for k, v in METHOD_LABELS.items() if v == self._method.value)
        self.session.set_method(method)

    def _on_stability(self, event) -> None:
        if event.client is None:
            return
        on = bool(self._stability_on.value)
        self._stability_value.disabled = not on
        self.session.set_stability_threshold(float(self._stability_value.value) if on else None)

    def _on_edit_button(self, event) -> None:
        choice = event.target.value
        if choice == "Undo":
            self.session.undo() or self._say("nothing to undo")
        elif choice == "Redo":
            self.session.redo() or self._say("nothing to redo")
        else:
            self.session.clear()

    def _select(self, node: int | None) -> None:
        self._selected = node
        targets = self.session.targets
        if node is None or node not in targets:
            self._selected = None
            self._shown_target = None
            self._sel_text.content = "none: click the object"
            self._show_selection_fields(False)
        else:
            self._sel_text.content = f"node **{node}**"
            # push only when the target itself moved (a drag, undo): comparing with the field's
            # value would overwrite a keystroke that arrived just before its callback ran
            shown = self._shown_target
            if shown is None or shown[0] != node or not np.allclose(shown[1], targets[node], rtol=0.0, atol=5e-4):
                self._shown_target = (node, targets[node].copy())
                for f, v in zip(self._sel_fields, targets[node]):
                    f.value = float(v)
            self._show_selection_fields(True)

    def _show_selection_fields(self, visible: bool) -> None:
        for handle in (*self._sel_fields, self._sel_remove):
            if handle.visible != visible:
                handle.visible = visible

    def _on_selected_moved(self, event) -> None:
        node = self._selected
        if event.client is None or node is None:
            return
        p = np.array([f.value for f in self._sel_fields], dtype=np.float64)
        current = self.session.targets.get(node)
        if current is None or np.allclose(p, current, rtol=0.0, atol=1e-9):
            return  # the echo of our own display update, not an edit
        # the browser sends every keystroke ("0", "0.3", "0.35"): typing into one target within
        # a moment is one undo step
        now = time.monotonic()
        if self._typing is None or self._typing[0] != node or now - self._typing[1] > 1.5:
            self.session.begin_edit()
        self._typing = (node, now)
        self.session.move_target(node, p)
        self._shown_target = (node, p.copy())  # the field already shows it (set after the move: see _select)

    def _on_remove_selected(self, event) -> None:
        if self._selected is not None:
            self.session.remove_target(self._selected)
            self._select(None)

    def _show_grip(self, name: str) -> None:
        """Put a grip's box into the fields (in mm) without taking it as an edit."""
        center, size = self.grips.box(name)
        self._showing_grip = True
        try:
            for f, v in zip(self._grip_fields, np.concatenate([center, size]) * 1e3):
                f.value = round(float(v), 3)
        finally:
            self._showing_grip = False

    def _grip_summary(self) -> str:
        counts = " · ".join(f"{n}: {len(self.grips.nodes(n))} nodes" for n in self.grips.names)
        return "  \n".join([counts] + [f"⚠ {p}" for p in self.grips.problems()])

    def _on_grip_chosen(self, event) -> None:
        self._show_grip(self._grip_name.value)

    def _on_grip_field(self, event) -> None:
        if self._showing_grip:
            return
        v = np.array([f.value for f in self._grip_fields], dtype=np.float64) * 1e-3
        self.grips.set_box(self._grip_name.value, v[:3], v[3:])
        self._grip_text.content = self._grip_summary()

    def _on_grip_save(self, event) -> None:
        path = self._grip_file.value.strip()
        if not path:
            raise ValueError("name the scene file to save the grips in")
        saved = self.grips.save(path)
        held = ", ".join(f"{name} {len(nodes)} nodes" for name, _, nodes in saved.grips)
        self._say(f"saved {path} ({held}): load it with pliant gui --scene {path}")

    def _on_stream_button(self, event) -> None:
        if self.stream.active:
            self.stream.stop()
        else:
            kind = next(k for k, v in STREAM_LABELS.items() if v == self._stream_to.value)
            self.stream.start(kind, self._stream_address.value.strip())
        self._label_stream_button()

    def _label_stream_button(self) -> None:
        label = "Stop streaming" if self.stream.active else "Start streaming"
        if self._stream_button.label != label:
            self._stream_button.label = label

    # --- drawing (the refresh thread) ---------------------------------------------------------
    def refresh(self) -> None:
        """Redraw everything from the controller's latest state (called at ``rate`` Hz)."""
        session = self.session
        st = session.state()
        session.sample(st)
        x = np.asarray(st.x)
        poses = self._robot.forward_kinematics(st.theta)
        targets = session.targets
        with self.server.atomic():
            for i, frame in self._link_frames.items():
                frame.position = poses[i, :3, 3]
                frame.wxyz = wxyz_from_matrix(poses[i, :3, :3])
            self._mesh.vertices = session.surface.vertices(x)
            # the nodes the Grips tab's boxes select, once one was changed; else the held ones
            shown = self.grips.selected() if self.grips.edited else session.gripped
            self._gripped.points = x[shown].astype(np.float32)
            self._draw_grip_boxes(poses)
            self._draw_targets(x, targets)
            self._draw_centerline(x)
            self._status.content = self._status_text(st)
            self._draw_stream_status()
            if session.mode != self._shown_mode:  # undo, clear or a control-point drag changed it
                self._shown_mode = session.mode
                self._mode.value = MODE_LABELS[session.mode]
            if self._selected is not None:
                self._select(self._selected)  # follows drags, undo and removal

    def _draw_grip_boxes(self, poses) -> None:
        """Each grip's box, wireframe, where its gripper is now (the box is fixed in its frame);
        ``poses``: the links' poses refresh computed."""
        show = self._grip_boxes_on.value
        handles = self._grip_box_handles
        if not show:
            for h in handles.values():
                if h.visible:
                    h.visible = False
            return
        for name in self.grips.names:
            center, size = self.grips.box(name)
            T = poses[self._robot.link_index(self.grips.links[name])]
            h = handles.get(name)
            if h is None or tuple(h.dimensions) != tuple(size):
                if h is not None:
                    h.remove()
                h = handles[name] = self.server.scene.add_box(f"/grips/{name}", color=RED, dimensions=tuple(size),
                                                              wireframe=True)
            h.position = T[:3, :3] @ center + T[:3, 3]
            h.wxyz = wxyz_from_matrix(T[:3, :3])
            if not h.visible:
                h.visible = True

    def _draw_targets(self, x: np.ndarray, targets: dict[int, np.ndarray]) -> None:
        sc = self.server.scene
        for node in [n for n in self._target_handles if n not in targets]:
            self._target_handles.pop(node).remove()
        for node, p in targets.items():
            h = self._target_handles.get(node)
            if h is None:
                h = sc.add_icosphere(f"{self._targets_root}/node_{node}", radius=0.006, color=ORANGE,
                                     position=p)
                h.on_click(self._guard(lambda e, n=node: self._select(n)))
                h.on_drag(self._guard(lambda e, n=node: self._on_handle_drag(n, e), ordered=True))
                self._target_handles[node] = h
            else:
                h.position = p
        n = len(targets)
        if n != self._arrow_count:
            if self._arrows is not None:
                self._arrows.remove()
                self._arrows = None
            self._arrow_count = n
        if n == 0:
            return
        pts = np.stack([np.stack([x[k], p]) for k, p in targets.items()]).astype(np.float32)
        if self._arrows is None:
            self._arrows = sc.add_arrows(f"{self._targets_root}/arrows", pts, colors=ORANGE,
                                         shaft_radius=0.0015, head_radius=0.004, head_length=0.008)
        else:
            self._arrows.points = pts

    def _draw_centerline(self, x: np.ndarray) -> None:
        if not self.session.has_centerline:
            return
        sc = self.server.scene
        active = self.session.mode == "centerline"
        if not active and self._curve is not None:  # hidden: nothing to recompute
            self._show_centerline(False)
            return
        current = self.session.centerline_now(x)
        if self._current_line is None:
            self._current_line = sc.add_spline_catmull_rom("/centerline/current", points=current,
                                                           color=CURRENT_LINE, thickness=0.002)
        else:
            self._current_line.points = current
        cps = self.session.control_points
        curve = self.session.curve()
        if self._curve is None:
            self._curve = sc.add_spline_catmull_rom("/centerline/target", points=curve, color=ORANGE,
                                                    thickness=0.003)
            for i, p in enumerate(cps):
                h = sc.add_icosphere(f"/centerline/point_{i}", radius=0.01, color=ORANGE, position=p)
                h.on_drag(self._guard(lambda e, i=i: self._on_control_point_drag(i, e), ordered=True))
                self._cp_handles.append(h)
        else:
            self._curve.points = curve
            for h, p in zip(self._cp_handles, cps):
                h.position = p
        self._show_centerline(active)

    def _show_centerline(self, active: bool) -> None:
        for node in [self._current_line, self._curve, *self._cp_handles]:
            node.visible = active
        opacity = 0.4 if active else None  # the target curve runs inside the bar: see through it
        if self._mesh.opacity != opacity:
            self._mesh.opacity = opacity
        self._set_mesh_pickable(not active)

    def _draw_stream_status(self) -> None:
        s = self.stream.status()
        if not s["active"]:
            text = "not streaming" + (f"  \n⚠ {s['error']}" if s["error"] else "")
        else:
            arms = ", ".join(f"{arm} **{state}**" for arm, state in s["arms"].items())
            text = f"{STREAM_LABELS[s['kind']]}: {arms}  \npackets in {s['packets_in']}, out {s['packets_out']}"
            for arm, why in s["explain"].items():
                text += f"  \n{arm}: {why}"
            if s["measured"] is not None:
                lag = np.degrees(np.max(np.abs(s["measured"] - self.session.state().theta)))
                text += f"  \nmeasured joints within {lag:.1f}° of the published path"
            if s["error"]:
                text += f"  \n⚠ {s['error']}"
        self._stream_status.content = text
        self._label_stream_button()
