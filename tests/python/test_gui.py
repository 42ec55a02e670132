"""The browser GUI: its geometry and editing session directly, `pliant gui` as a command, and the
page itself in a real headless Chromium (Debian's, driven by Playwright), where every edit goes
through the GUI's own browser handlers: drags on the canvas, clicks on the panel's buttons."""

from __future__ import annotations

import io
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pliant import scenes
from pliant.gui import GuiApp, ShapingSession, StreamLink
from pliant.gui.geometry import Surface, catmull_rom, curve_length, drag_control_point, wxyz_from_matrix


def wait_for(predicate, timeout=20.0, poll=0.05):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return True
        time.sleep(poll)
    return predicate()


# --- geometry ---------------------------------------------------------------------------------
def test_catmull_rom_passes_through_its_control_points():
    P = np.array([[0, 0, 0], [0.1, 0.05, 0], [0.2, -0.02, 0.01], [0.3, 0, 0]], dtype=float)
    c = catmull_rom(P, samples_per_segment=8)
    assert c.shape == (3 * 8 + 1, 3)
    np.testing.assert_allclose(c[::8], P, atol=1e-15)
    line = catmull_rom(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float), 10)
    np.testing.assert_allclose(line[:, 1:], 0.0, atol=1e-15)
    assert np.all(np.diff(line[:, 0]) > 0)  # no overshoot at the ends with reflected end points
    with pytest.raises(ValueError, match="at least 2"):
        catmull_rom(P[:1])


def _turn_per_sample(curve):
    d = np.diff(curve, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    return np.degrees(np.max(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1, 1))))


def test_dragging_a_control_point_bends_the_curve_like_a_rod():
    k, length = 7, 0.32
    P = np.zeros((k, 3))
    P[:, 1] = np.linspace(0.16, -0.16, k)
    naive = P.copy()
    naive[3, 2] += 0.05
    Q = drag_control_point(P, 3, P[3] + [0, 0, 0.05], length)
    np.testing.assert_allclose(Q[3], P[3] + [0, 0, 0.05])  # the dragged point is where it was put
    curve = catmull_rom(Q)
    assert abs(curve_length(curve) - length) < 1e-4 * length  # as long as the bar
    assert curve_length(catmull_rom(naive)) > 1.1 * length  # moving the point alone stretches it
    assert _turn_per_sample(curve) < 0.3 * _turn_per_sample(catmull_rom(naive))  # no kink
    assert 0.3 * 0.05 < Q[2, 2] < 0.05 and 0.3 * 0.05 < Q[4, 2] < 0.05  # neighbours follow, less
    assert abs(Q[0, 2]) < 0.2 * 0.05  # the ends, far away, hardly
    with pytest.raises(IndexError):
        drag_control_point(P, 7, P[0], length)
    with pytest.raises(ValueError):
        drag_control_point(P, 3, [np.nan, 0, 0], length)


def test_quaternion_of_rotation_matrices():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        got = wxyz_from_matrix(R)
        assert abs(abs(got @ q) - 1.0) < 1e-12  # q and -q are the same rotation


def test_surface_picking():
    scene = scenes.yumi_bar()
    s = Surface(scene.mesh)
    x = scene.positions
    assert set(s.nodes) <= set(range(scene.mesh.num_nodes)) and s.faces.max() < len(s.nodes)
    top = int(s.nodes[np.argmax(x[s.nodes, 2] - 0.01 * np.abs(x[s.nodes, 0] - x[:, 0].mean()))])
    hit = s.pick(x, x[top] + [0, 0, 0.3], [0, 0, -1])
    assert hit is not None
    node, point = hit
    assert np.linalg.norm(x[node] - x[top]) < 0.011  # a node of the face right under the ray
    assert point[2] <= x[top, 2] + 1e-9
    assert s.pick(x, x[top] + [0, 0, 0.3], [0, 0, 1]) is None  # pointing away
    assert s.pick(x, [0, 0, 0], [np.nan, 0, 0]) is None
    assert s.pick(x, [0, 0, 0], [0, 0, 0]) is None


def hex_rgb(color: str) -> np.ndarray:
    return np.array([int(color[k:k + 2], 16) for k in (1, 3, 5)])


def shade_columns(img) -> int:
    """Columns of an error-plot image where the edit shading shows over at least 20 pixels."""
    from pliant.gui.plot import EDIT_COLOR

    rgb = img[..., :3].astype(float) * (255.0 if img.dtype != np.uint8 else 1.0)
    shade = np.all(np.abs(rgb - hex_rgb(EDIT_COLOR)) < 12, axis=2)
    return int(np.sum(shade.sum(axis=0) >= 20))


def test_error_plot_image():
    from matplotlib.figure import Figure

    from pliant.gui.plot import CURVE_COLOR, EDIT_COLOR, draw_error_trace, edit_spans, render_error_trace

    assert edit_spans([1.0, 1.1, 1.2, 3.0, 3.05]) == [(1.0, 1.2), (3.0, 3.05)]
    assert edit_spans([]) == []
    # the shading is a different colour from the curve: pale, and not its hue
    assert np.abs(hex_rgb(EDIT_COLOR) - hex_rgb(CURVE_COLOR)).max() > 150
    t = np.linspace(100, 110, 200)  # a session running for a while: the axis counts back from now
    ax = Figure().add_subplot()
    draw_error_trace(ax, t, 5 + 4 * np.sin(t), changes=[102.0, 102.1])
    assert ax.get_xlim() == (-60.0, 0.0)
    (line,) = ax.get_lines()
    assert line.get_xdata()[-1] == 0.0 and line.get_xdata()[0] == pytest.approx(-10.0)
    (span,) = ax.patches
    x0, x1 = span.get_x(), span.get_x() + span.get_width()
    assert x0 < -7.9 and x1 > -7.9 and x1 - x0 >= 0.02 * 60  # the edit of 0.1 s as a visible band
    img = render_error_trace(t, 5 + 4 * np.sin(t), changes=[102.0, 102.1], size=(360, 180))
    assert img.shape == (180, 360, 3) and img.dtype == np.uint8
    orange = np.all(np.abs(img.astype(int) - hex_rgb(CURVE_COLOR)) < 40, axis=2)
    assert orange.sum() > 300 and shade_columns(img) >= 3
    empty = render_error_trace([], [])
    assert not np.any(np.all(np.abs(empty.astype(int) - hex_rgb(CURVE_COLOR)) < 40, axis=2))


# --- the editing session ----------------------------------------------------------------------
@pytest.fixture
def session():
    s = ShapingSession(scenes.yumi_bar())
    yield s
    s.close()


def test_session_targets_undo_and_clear(session):
    st0 = session.state()
    assert not np.isfinite(st0.error)  # no target yet
    node = int(session.surface.nodes[len(session.surface.nodes) // 2])
    session.add_target(node)
    p0 = session.targets[node]
    np.testing.assert_allclose(p0, st0.x[node])
    session.begin_edit()
    session.move_target(node, p0 + [0.0, 0.0, 0.03])
    assert wait_for(lambda: session.settled and session.state().error < 1e-3, 20)
    theta_moved = session.state().theta.copy()
    assert np.max(np.abs(theta_moved - st0.theta)) > 1e-3
    assert session.undo()  # back to the target where the node was
    np.testing.assert_allclose(session.targets[node], p0)
    assert wait_for(lambda: session.settled and np.max(np.abs(session.state().theta - theta_moved)) > 1e-3)
    session.clear()
    assert session.targets == {}
    assert session.undo() and node in session.targets
    assert session.remove_target(node) and not session.remove_target(node)
    while session.undo():
        pass
    assert session.targets == {} and not session.can_undo


def test_session_rejects_bad_edits(session):
    with pytest.raises(ValueError, match="outside"):
        session.add_target(10**6)
    node = int(session.surface.nodes[0])
    with pytest.raises(ValueError, match="finite"):
        session.add_target(node, [np.nan, 0, 0])
    with pytest.raises(KeyError):
        session.move_target(node, [0.4, 0, 0.3])
    with pytest.raises(ValueError, match="unknown optimizer"):
        session.set_method("newton")
    with pytest.raises(ValueError, match="unknown mode"):
        session.set_mode("free")
    assert session.targets == {}  # nothing half-done


def test_session_centerline_mode(session):
    cps = session.control_points
    assert cps.shape == (7, 3)
    np.testing.assert_allclose(session.curve()[0], cps[0])
    theta0 = session.state().theta.copy()
    session.set_mode("centerline")
    session.begin_edit()
    session.move_control_point(2, cps[2] + [0.0, 0.0, 0.04])
    assert wait_for(lambda: session.settled and np.max(np.abs(session.state().theta - theta0)) > 1e-3)
    assert np.isfinite(session.state().error)
    session.set_mode("nodes")
    assert wait_for(lambda: not np.isfinite(session.state().error), 20)  # no target in node mode yet
    assert session.undo() and session.mode == "centerline"
    np.testing.assert_allclose(session.control_points[2], cps[2] + [0.0, 0.0, 0.04])
    with pytest.raises(IndexError):
        session.move_control_point(9, cps[0])


def test_session_undo_and_redo_restore_the_state(session):
    node = int(session.surface.nodes[len(session.surface.nodes) // 2])
    first = session.node_position(node) + [0.0, 0.0, 0.02]
    session.add_target(node, first)
    assert wait_for(lambda: session.settled, 30)
    a = session.state()
    assert a.status_text == "converged" and a.error < 5e-4
    session.begin_edit()  # a drag to a second target
    session.move_target(node, first + [0.02, 0.0, 0.03])
    assert wait_for(lambda: session.settled, 30)
    b = session.state()
    assert np.max(np.abs(b.theta - a.theta)) > 0.01
    assert session.undo() and session.can_redo
    np.testing.assert_allclose(session.targets[node], first)
    assert wait_for(lambda: session.settled, 30)
    back = session.state()
    assert back.error <= a.error + 1e-4  # the earlier error, within 0.1 mm
    assert np.max(np.abs(back.theta - a.theta)) < 0.02 and back.snap_throughs == 0
    assert session.redo() and not session.can_redo
    np.testing.assert_allclose(session.targets[node], first + [0.02, 0.0, 0.03])
    assert wait_for(lambda: session.settled, 30)
    again = session.state()
    assert again.error <= b.error + 1e-4 and np.max(np.abs(again.theta - b.theta)) < 0.02
    assert not session.redo()  # nothing more to redo
    session.add_target(int(session.surface.nodes[0]))  # a new edit forgets what could be redone
    assert session.undo() and session.can_redo
    session.add_target(int(session.surface.nodes[0]))
    assert not session.can_redo


def test_session_undo_of_a_settled_state_shows_it_as_it_was(session):
    # a centre-line the bar cannot take (best reachable at a joint limit's barrier, where the
    # optimizer stops by its stall rule): undo and redo come back to the very state that was
    # seen, not to a state the optimizer crept on to from it (2.8 mm away before)
    session.set_mode("centerline")

    def drag_point(index, offset):
        start = session.control_points[index]
        session.begin_edit()
        for k in range(1, 7):
            session.move_control_point(index, start + np.asarray(offset) * k / 6)

    drag_point(3, [0.0, 0.0, 0.04])
    assert wait_for(lambda: session.settled, 30)
    a = session.state()
    drag_point(5, [0.0, 0.0, -0.03])
    assert wait_for(lambda: session.settled, 30)
    b = session.state()
    assert np.max(np.abs(b.x - a.x)) > 1e-3
    for step, seen in ((session.undo, a), (session.redo, b)):
        assert step()
        assert wait_for(lambda: session.settled, 30)
        back = session.state()
        assert back.status_text == seen.status_text
        assert np.max(np.abs(back.x - seen.x)) < 1e-4, np.max(np.abs(back.x - seen.x))
        assert abs(back.error - seen.error) < 1e-5


def test_session_undo_states_from_before_a_model_update_are_confirmed(session):
    # a state settled under the old model is not shown as settled under the new one: the
    # optimizer confirms it (the correction would otherwise be lost on undo)
    calls = []
    restore = session._ctl.restore

    def recording(*args, **kwargs):
        calls.append(kwargs.get("settled"))
        return restore(*args, **kwargs)

    session._ctl.restore = recording
    node = int(session.surface.nodes[len(session.surface.nodes) // 2])
    session.add_target(node, session.node_position(node) + [0.0, 0.0, 0.01])
    assert wait_for(lambda: session.settled, 30)
    session.begin_edit()  # a drag: the state before it is the undo state
    session.move_target(node, session.targets[node] + [0.0, 0.0, 0.01])
    assert wait_for(lambda: session.settled, 30)
    assert session.undo() and calls == [True]  # settled there, the same model
    assert wait_for(lambda: session.settled, 30)
    assert session.redo()
    assert wait_for(lambda: session.settled, 30)
    parameters = session.scene.core.parameters
    material = parameters.material
    material.youngs_modulus *= 0.8
    parameters.material = material
    session.set_parameters(parameters)
    assert wait_for(lambda: session.state().parameters_version == 1, 30)
    assert session.undo() and calls[-1] is False
    assert wait_for(lambda: session.settled, 30)


def test_session_optimizer_switch_keeps_the_targets(session):
    node = int(session.surface.nodes[len(session.surface.nodes) // 3])
    p = session.node_position(node) + [0.0, 0.01, 0.0]
    session.add_target(node, p)
    assert wait_for(lambda: session.settled, 20)
    session.set_method("bfgs")
    assert wait_for(lambda: not session.switching, 30)
    assert session.method == "bfgs" and session.error_message is None
    np.testing.assert_allclose(session.targets[node], p)
    assert wait_for(lambda: np.isfinite(session.state().error), 30)  # the new controller has the target
    session.set_method("gauss_newton")
    assert wait_for(lambda: not session.switching and session.settled, 60)
    assert session.state().error < 1e-3


def end_faces_pushed_together(scene, distance):
    """The nodes of both end faces of a bar, and targets moving them ``distance`` (m) toward each other."""
    X, axis = scene.positions, scene.axis
    along = (X - X.mean(axis=0)) @ axis
    first, last = np.flatnonzero(along < along.min() + 1e-6), np.flatnonzero(along > along.max() - 1e-6)
    targets = np.concatenate([X[first] + distance * axis, X[last] - distance * axis])
    return np.concatenate([first, last]), targets


def test_session_stability_threshold_reconfigures_from_the_state_reached(session):
    """Compressed by 25 mm the bar buckles (margin ~1700 from ~7300 1/s^2); a threshold of 4000
    set then holds it back (best reachable, stability), cleared it buckles again. Each change
    restarts the controller from where the robot and bar are, with the same targets."""
    from pliant import control

    assert session.stability_threshold is None  # off by default
    nodes, targets = end_faces_pushed_together(session.scene, 0.025)
    for n, p in zip(nodes, targets):
        session.add_target(int(n), p)
    assert wait_for(lambda: session.settled, 60)
    free = session.state()
    assert free.status_text == "converged" and free.stability_margin < 2500
    session.set_stability_threshold(4000.0)
    assert wait_for(lambda: not session.switching, 30)
    first = session.state()  # the new controller starts from the state reached, not from theta0
    assert np.max(np.abs(first.theta - free.theta)) < 0.01 < np.max(np.abs(free.theta - session.scene.theta0))
    assert session.stability_threshold == 4000.0 and session.error_message is None
    assert wait_for(lambda: session.settled, 60)
    held = session.state()
    assert held.status == control.ControlStatus.BEST_REACHABLE
    assert held.active_constraint == control.ActiveConstraint.STABILITY
    assert held.stability_margin > 1.2 * free.stability_margin and held.error > free.error
    assert sorted(session.targets) == sorted(int(n) for n in nodes)
    np.testing.assert_allclose(np.array([session.targets[int(n)] for n in nodes]), targets)
    session.set_stability_threshold(None)
    assert wait_for(lambda: not session.switching and session.settled, 60)
    assert session.stability_threshold is None
    assert session.state().status_text == "converged" and session.state().stability_margin < 2500


def test_session_rejects_bad_stability_thresholds(session):
    for bad, message in ((0.0, "positive finite margin"), (-3000.0, "positive finite margin"),
                         (float("nan"), "positive finite margin"), (float("inf"), "positive finite margin"),
                         ("high", "must be a number"), ([3000.0], "must be a number")):
        with pytest.raises(ValueError, match=message):
            session.set_stability_threshold(bad)
        with pytest.raises(ValueError, match=message):
            ShapingSession(session.scene, stability_threshold=bad)  # refused before it makes a controller
    assert session.stability_threshold is None and not session.switching


def test_concurrent_optimizer_switches_end_with_one_controller(session):
    import threading

    with pytest.raises(ValueError, match="unknown optimizer 'ipopt'"):
        session.set_method("ipopt")  # runs whole solves, not steps: not interactive
    threads = [threading.Thread(target=session.set_method, args=(m,)) for m in ("lbfgs", "bfgs", "lbfgs", "gauss_newton")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30.0)
        assert not t.is_alive(), "set_method hangs"
    assert wait_for(lambda: not session.switching, 30)
    assert session.error_message is None
    assert session._ctl.method == session.method and session._ctl.running


def test_a_dead_controller_is_reported():
    from pliant import control

    class Failing(control.UserTerm):
        def value(self, x, theta):
            raise ArithmeticError("the user term broke")

        def gradient(self, x, theta):
            raise ArithmeticError("the user term broke")

    class Session(ShapingSession):
        def _make_controller(self, method, stability_threshold):
            return control.Controller(self.scene, method=method, terms=[Failing("failing")])

    s = Session(scenes.yumi_bar())
    try:
        assert wait_for(lambda: s.state() is not None and s.error_message is not None, 20)
        assert "the user term broke" in s.error_message
    finally:
        with pytest.raises(RuntimeError, match="the user term broke"):
            s.close()


def test_trace_counts_past_its_limit():
    from pliant.gui.session import Trace

    tr = Trace(limit=5)
    for k in range(12):
        tr.add(0.1 * k, 0.001 * k)
    tr.add(2.0, float("nan"))  # no target: not a sample
    times, errors, changes, count = tr.snapshot()
    assert count == 12 and len(times) == 5 and errors[-1] == pytest.approx(11.0)


def test_frame_scene_has_no_centerline_mode():
    s = ShapingSession(scenes.yumi_frame())
    try:
        assert not s.has_centerline
        with pytest.raises(ValueError, match="no bar axis"):
            s.set_mode("centerline")
        assert s.mode == "nodes"
    finally:
        s.close()


def test_lighting_choice(monkeypatch):
    import viser

    sent = []  # what the app asked viser for
    for method in ("configure_environment_map", "configure_default_lights", "add_light_hemisphere"):
        real = getattr(viser.SceneApi, method)
        monkeypatch.setattr(viser.SceneApi, method, lambda self, *a, _m=method, _r=real, **k:
                            (sent.append((_m, a, k)), _r(self, *a, **k))[1])
    scene = scenes.yumi_bar()
    expected = {
        # viser's environment map (its default) off, a hemisphere light, shadows as chosen
        "plain": [("configure_environment_map", (None,), {}), ("add_light_hemisphere", ("/lights/hemisphere",)),
                  ("configure_default_lights", (), {"enabled": True, "cast_shadow": False})],
        "shadows": [("configure_environment_map", (None,), {}), ("add_light_hemisphere", ("/lights/hemisphere",)),
                    ("configure_default_lights", (), {"enabled": True, "cast_shadow": True})],
        "environment": [],  # viser's own image-based lighting with shadows, untouched
    }
    for lighting, calls in expected.items():
        sent.clear()
        app = GuiApp(scene, port=0, lighting=lighting)
        try:
            assert app.lighting == lighting
            assert [c[:2] if c[0] == "add_light_hemisphere" else c for c in sent] == calls, lighting
        finally:
            app.close()
    with pytest.raises(ValueError, match="lighting must be one of plain, shadows, environment, got 'sun'"):
        GuiApp(scene, port=0, lighting="sun")


def test_stream_link_follows_the_source_on_the_simulator():
    theta = np.array(scenes.yumi_bar().theta0)
    link = StreamLink(lambda: theta)
    with pytest.raises(ValueError, match="'sim' or 'robot'"):
        link.start("serial")
    link.start("sim")
    try:
        assert wait_for(lambda: link.status()["arms"] == {"left": "running", "right": "running"}, 20)
        assert wait_for(lambda: link.status()["measured"] is not None
                        and np.max(np.abs(link.status()["measured"] - theta)) < 0.02, 30)
        assert link.status()["packets_out"] > 10
    finally:
        link.stop()
    assert not link.status()["active"]


# --- `pliant gui` -----------------------------------------------------------------------------
PLIANT = [sys.executable, "-m", "pliant.cli"]


def test_cli_gui_runs_for_a_duration():
    r = subprocess.run(PLIANT + ["gui", "--port", "0", "--duration", "1.5", "--lighting", "environment"],
                       capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "open http://127.0.0.1:" in r.stdout and "stopped" in r.stdout


def test_cli_gui_stops_on_ctrl_c():
    # a Ctrl-C in a terminal: the child gets SIGINT's default handling even where the suite runs
    # with it ignored (a background job of a shell without job control ignores SIGINT, and its
    # children inherit that, so Python would never raise KeyboardInterrupt)
    p = subprocess.Popen(PLIANT + ["gui", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = ""
        t0 = time.monotonic()
        while "open http" not in line and time.monotonic() - t0 < 60:
            line = p.stdout.readline()
        assert "open http://127.0.0.1:" in line
        p.send_signal(signal.SIGINT)  # at once: from that line on, Ctrl-C stops it cleanly
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err


@pytest.mark.parametrize("args, message", [
    (["--port", "70000"], "--port must be in"),
    (["--scene", "frame", "--mesh", "x.msh"], "--mesh is for the bar scene"),
    (["--mesh", "no-such-mesh.msh"], "no-such-mesh.msh"),
    (["--method", "newton"], "unknown --method"),
    (["--method", "ipopt"], "Ipopt runs whole solves"),
    (["--duration", "-1"], "--duration must be a positive finite number"),
    (["--scene", "torus"], "--scene must be bar, frame or a scene file (.yaml), got 'torus'"),
    (["--scene", "missing.yaml"], "missing.yaml: no such scene file"),
    (["--lighting", "sun"], "argument --lighting: invalid choice: 'sun'"),
])
def test_cli_gui_bad_arguments(args, message):
    r = subprocess.run(PLIANT + ["gui"] + args, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr


# --- the page in headless Chromium ------------------------------------------------------------
CHROMIUM = shutil.which("chromium")


def project(camera, point, width, height):
    """Pixel of a world point in the client's camera (three.js: vertical fov, centred pinhole)."""
    pos, look, up = (np.asarray(v, dtype=np.float64) for v in (camera.position, camera.look_at, camera.up_direction))
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(point, dtype=np.float64) - pos
    t = np.tan(camera.fov / 2)
    nx = (d @ r) / ((d @ f) * t * camera.aspect)
    ny = (d @ u) / ((d @ f) * t)
    return (nx + 1) / 2 * width, (1 - ny) / 2 * height


@pytest.fixture(scope="module")
def browser():
    assert CHROMIUM is not None, "Debian's chromium is needed for the GUI tests (.ci/setup.sh installs it)"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM,
                               args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        try:
            yield b
        finally:
            b.close()


def open_page(browser, app):
    """A page on the app in a 1200 x 900 window (the size the panel must fit), once the first
    frames are drawn: (page, client, page errors)."""
    page = browser.new_page(viewport={"width": 1200, "height": 900})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(app.url)
    # the scene's canvas: the page has others (0 x 0 until used), and the first in the DOM may be
    # one of those, which a selector wait would wait on for ever
    page.wait_for_function("() => [...document.querySelectorAll('canvas')].some(c => c.width > 0 && c.height > 0)",
                           timeout=60000)
    assert wait_for(lambda: len(app.server.get_clients()) == 1, 30)
    client = next(iter(app.server.get_clients().values()))
    assert wait_for(lambda: client.camera.image_width > 0, 30)
    assert wait_for(lambda: drawn(screenshot(page)), 60), "the first frames"
    return page, client, errors


@pytest.fixture(scope="module")
def browser_app(browser):
    app = GuiApp(scenes.yumi_bar(), port=0).start()
    try:
        page, client, errors = open_page(browser, app)
        yield app, page, client, errors
    finally:
        app.close()


def panel_overflow(page) -> float:
    """How many pixels of the panel's content lie below its visible part (0: nothing cut off)."""
    return page.evaluate("""() => {
        const v = document.querySelector('.mantine-ScrollArea-viewport');
        return v.scrollHeight - v.clientHeight; }""")


def text_overflows(page) -> list:
    """(value, overflow px) of every visible panel input whose text is wider than the input."""
    return page.evaluate("""() => [...document.querySelectorAll('input')]
        .filter(e => e.offsetParent !== null && e.scrollWidth > e.clientWidth)
        .map(e => [e.value, e.scrollWidth - e.clientWidth])""")


def screenshot(page):
    """The page as an (h, w, 3) float image in [0, 1]."""
    import matplotlib.image

    return matplotlib.image.imread(io.BytesIO(page.screenshot()), format="png")[..., :3]


def bar_and_robot_pixels(img):
    """(bar-coloured, robot-grey) pixel counts left of the panel."""
    scene_part = img[:, : int(0.6 * img.shape[1])]
    r, g, b = scene_part[..., 0], scene_part[..., 1], scene_part[..., 2]
    bar = int(np.sum((b - r > 0.2) & (g - r > 0.1)))  # the bar's light blue, shaded or not
    grey = int(np.sum((np.ptp(scene_part, axis=2) < 0.03) & (scene_part.mean(axis=2) > 0.3)
                      & (scene_part.mean(axis=2) < 0.85)))
    return bar, grey


def drawn(img):
    """The bar and the robot are on the page."""
    bar, grey = bar_and_robot_pixels(img)
    return bar > 500 and grey > 5000


def orange_near(img, px, radius=6):
    """Whether a handle's orange is drawn within radius pixels of px (page pixels), not the bar's
    blue or the robot's grey."""
    x, y = int(round(px[0])), int(round(px[1]))
    patch = img[max(0, y - radius): y + radius + 1, max(0, x - radius): x + radius + 1]
    r, g, b = patch[..., 0], patch[..., 1], patch[..., 2]
    # lit, the orange reads as tan (about 0.83, 0.75, 0.55): red over green over blue
    return bool(np.any((r - b > 0.2) & (r > g) & (g - b > 0.1)))


def drag(page, start, end, steps=6):
    page.mouse.move(*start)
    page.mouse.down()
    for k in range(1, steps + 1):
        f = k / steps
        page.mouse.move(start[0] + f * (end[0] - start[0]), start[1] + f * (end[1] - start[1]))
        time.sleep(0.06)  # viser throttles pointer moves to about 20 Hz
    time.sleep(0.2)
    page.mouse.up()


def choose(page, dropdown, option):
    """Pick an option of one of the panel's dropdowns, as a user does."""
    page.get_by_role("combobox", name=dropdown).click()
    page.get_by_role("option", name=option).click()


def canvas_size(page):
    box = page.locator("canvas").first.bounding_box()
    return box["width"], box["height"]


def test_page_renders_robot_and_mesh(browser_app):
    app, page, client, errors = browser_app
    img = screenshot(page)
    w, h = canvas_size(page)
    assert img.shape[0] >= h - 1 and img.shape[1] >= w - 1
    scene_part = img[:, : int(0.6 * img.shape[1])]  # left of the panel
    not_white = np.mean(np.any(scene_part < 0.9, axis=2))
    assert not_white > 0.1, f"only {not_white:.1%} of the view is drawn"
    bar_pixels, grey = bar_and_robot_pixels(img)
    assert bar_pixels > 500, f"the bar is not visible ({bar_pixels} bar-coloured pixels)"
    assert grey > 5000, f"the robot is not visible ({grey} grey pixels)"
    assert page.get_by_text("Mean target error").count() == 1
    assert page.get_by_text("In centre-line mode drag the curve's points").count() == 1  # a bar has one
    assert panel_overflow(page) <= 0
    assert not errors, errors


def test_dragging_the_object_sets_a_target_and_moves_the_robot(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    assert session.targets == {} and len(session.trace.times) == 0
    theta0 = session.state().theta.copy()
    x = session.state().x
    cam = client.camera
    hit = session.pick(cam.position, x.mean(axis=0) - np.asarray(cam.position))
    assert hit is not None
    node, point = hit
    w, h = canvas_size(page)
    px = project(cam, point, w, h)
    drag(page, px, (px[0], px[1] - 180))  # pull the middle of the bar up, far
    assert wait_for(lambda: len(session.targets) == 1, 10), "no target from the drag"
    (dragged, target), = session.targets.items()
    assert np.linalg.norm(x[dragged] - point) < 0.012  # the node under the pointer
    assert np.linalg.norm(target - x[dragged]) > 0.03, "the target did not follow the pointer"
    assert wait_for(lambda: session.settled, 30)
    assert np.max(np.abs(session.state().theta - theta0)) > 0.02, "the joint angles did not change"
    errs = np.asarray(session.trace.errors_mm)
    assert len(errs) > 3 and np.ptp(errs) > 0.1, "the error trace did not change"
    updates = app.plot_updates
    assert wait_for(lambda: app.plot_updates > updates, 10), "the error plot is not redrawn"
    assert not errors, errors


def test_dragging_a_handle_moves_its_target_and_undo_restores_it(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    (node, before), = session.targets.items()
    w, h = canvas_size(page)
    px = project(client.camera, before, w, h)
    drag(page, px, (px[0] + 120, px[1] + 40))
    assert wait_for(lambda: np.linalg.norm(session.targets[node] - before) > 0.02, 10), "the handle did not drag"
    assert len(session.targets) == 1
    page.get_by_role("button", name="Undo").click()
    assert wait_for(lambda: np.linalg.norm(session.targets[node] - before) < 1e-9, 10)
    assert not errors, errors


def field_text(value: float) -> str:
    """How a panel number field of step 0.001 shows a value: 3 decimals, no trailing zeros."""
    return f"{value:.3f}".rstrip("0").rstrip(".")


def target_fields(page, shown):
    """The three number inputs of the panel's "Target (m)", found by the values they show."""
    inputs = page.locator("input")
    values = [inputs.nth(i).input_value() for i in range(inputs.count())]
    i = next((i for i in range(len(values) - 2) if values[i:i + 3] == shown), None)
    return None if i is None else [inputs.nth(i + k) for k in range(3)]


def test_typing_the_selected_target_moves_it(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    (node, before), = session.targets.items()
    app._select(node)  # as a click on its handle does
    shown = [field_text(v) for v in before]
    assert wait_for(lambda: target_fields(page, shown) is not None, 10), "the panel does not show the target"
    z = target_fields(page, shown)[2]
    z.fill(f"{before[2] + 0.02:.3f}")  # one input event (typing key by key passes through partial values)
    z.press("Tab")
    assert wait_for(lambda: abs(session.targets[node][2] - round(before[2] + 0.02, 3)) < 1e-9, 10), \
        f"typed, but the target is {session.targets[node]}"
    np.testing.assert_allclose(session.targets[node][:2], before[:2])
    page.get_by_role("button", name="Undo").click()
    assert wait_for(lambda: np.linalg.norm(session.targets[node] - before) < 1e-9, 10)
    assert not errors, errors


def test_negative_target_values_fit_their_fields(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    (node, before), = session.targets.items()
    session.begin_edit()
    session.move_target(node, [before[0], -0.2334, -0.1])
    app._select(node)
    assert wait_for(lambda: target_fields(page, [field_text(before[0]), "-0.233", "-0.1"]) is not None, 10), \
        "the panel does not show the target"
    assert text_overflows(page) == []  # "-0.233" whole, not cut to "-0.23"
    assert panel_overflow(page) <= 0  # a target selected, the panel still fits the window
    assert session.undo()
    assert not errors, errors


def test_error_plot_shades_the_edits(browser_app):
    """The plot in the page shows the edits as bands, not as lines one pixel wide."""
    app, page, client, errors = browser_app
    session = app.session
    session.begin_edit()
    node, p = next(iter(session.targets.items()))
    session.move_target(node, p + [0.0, 0.0, 0.005])
    count = session.trace.count
    assert wait_for(lambda: session.trace.count > count + 5, 10)
    updates = app.plot_updates
    assert wait_for(lambda: app.plot_updates > updates + 1, 10), "the error plot is not redrawn"
    time.sleep(0.5)  # the browser shows the new image
    # the plot's image, once the browser has one loaded (it swaps the element at each redraw)
    find_plot = """() => { const img = [...document.querySelectorAll('img')].find(i => i.naturalWidth === 360);
                           if (!img) return null;
                           const r = img.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; }"""
    found = []
    assert wait_for(lambda: found.append(page.evaluate(find_plot)) or found[-1] is not None, 10), "no plot image"
    box = found[-1]
    img = screenshot(page)
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    assert shade_columns(img[y0:y1, x0:x1]) >= 3
    assert session.undo()
    assert not errors, errors


def test_deselecting_hides_the_target_fields(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    (node, target), = session.targets.items()
    app._select(node)
    shown = [field_text(v) for v in target]
    assert wait_for(lambda: target_fields(page, shown) is not None, 10)
    page.get_by_role("button", name="Remove target").click()
    assert wait_for(lambda: session.targets == {}, 10)
    page.get_by_text("none: click the object").wait_for(timeout=10000)
    # no field keeps showing the removed target's coordinates, greyed or not
    assert wait_for(lambda: target_fields(page, shown) is None, 10)
    assert page.get_by_role("button", name="Remove target").count() == 0
    assert session.undo() and node in session.targets  # back for the tests that follow
    assert not errors, errors


def test_stability_threshold_from_the_panel(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    assert session.stability_threshold is None
    page.get_by_text("stability margin").wait_for(timeout=10000)
    page.get_by_role("checkbox", name="Keep stable").check()
    assert wait_for(lambda: session.stability_threshold == 3000.0 and not session.switching, 20)
    page.get_by_text("kept above 3000").wait_for(timeout=10000)
    margin = page.get_by_label("Min. margin (1/s²)")
    margin.fill("2500")
    margin.press("Tab")
    assert wait_for(lambda: session.stability_threshold == 2500.0 and not session.switching, 20)
    page.get_by_text("kept above 2500").wait_for(timeout=10000)
    page.get_by_role("checkbox", name="Keep stable").uncheck()
    assert wait_for(lambda: session.stability_threshold is None and not session.switching, 20)
    assert session.error_message is None and session.state().stability_margin > 0
    assert not errors, errors


def test_centerline_mode_from_the_panel(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    choose(page, "Mode", "Centre-line")
    assert wait_for(lambda: session.mode == "centerline", 10)
    assert session.targets == {}  # centre-line mode replaces the node targets
    assert wait_for(lambda: session.settled, 30)
    theta = session.state().theta.copy()
    cps = session.control_points
    w, h = canvas_size(page)
    px = project(client.camera, cps[1], w, h)
    assert wait_for(lambda: orange_near(screenshot(page), px), 20), "the control point is not drawn"
    drag(page, px, (px[0], px[1] + 90))
    assert wait_for(lambda: np.linalg.norm(session.control_points[1] - cps[1]) > 0.01, 10), "no control point drag"
    assert wait_for(lambda: np.max(np.abs(session.state().theta - theta)) > 1e-3, 30), "the robot did not move"
    assert not errors, errors


def test_streaming_buttons_drive_the_simulated_controller(browser_app):
    app, page, client, errors = browser_app
    page.get_by_role("tab", name="Robot (EGM streaming)").click()
    page.get_by_role("button", name="Start streaming").click()
    assert wait_for(lambda: app.stream.status()["arms"] == {"left": "running", "right": "running"}, 20)
    page.get_by_text("left running").first.wait_for(timeout=10000)  # the state shown in the panel
    page.get_by_text("measured joints within").wait_for(timeout=10000)
    assert panel_overflow(page) <= 0  # the whole streaming status is in the window
    page.get_by_role("tab", name="Shape").click()
    page.get_by_text("streaming: left running, right running").wait_for(timeout=10000)  # in the status too
    page.get_by_role("tab", name="Robot (EGM streaming)").click()
    page.get_by_role("button", name="Stop streaming").click()
    assert wait_for(lambda: not app.stream.status()["active"], 20)
    page.get_by_text("not streaming").wait_for(timeout=10000)
    page.get_by_role("tab", name="Shape").click()
    page.get_by_role("button", name="Clear targets").click()
    assert wait_for(lambda: app.session.targets == {} and app.session.mode == "nodes", 10)
    assert not errors, errors


def test_grips_are_picked_in_the_panel_and_saved_as_a_scene_file(browser_app, tmp_path):
    from pliant.gui import GripEditor

    app, page, client, errors = browser_app
    page.get_by_role("tab", name="Grips").click()
    page.get_by_text("left: 32 nodes · right: 32 nodes").wait_for(timeout=10000)
    try:
        assert wait_for(lambda: len(app._gripped.points) == 64, 10)  # red: the nodes held now
        # the left box narrowed along the gripper's x: it holds fewer nodes, and they turn red
        size_x = page.get_by_label("size x (mm)")
        size_x.fill("20")
        size_x.press("Tab")
        assert wait_for(lambda: app.grips.edited and 0 < len(app.grips.nodes("left")) < 32, 10), app.grips.box("left")
        left = app.grips.nodes("left")
        page.get_by_text(f"left: {len(left)} nodes · right: 32 nodes").wait_for(timeout=10000)
        assert wait_for(lambda: len(app._gripped.points) == len(left) + 32, 10)
        page.get_by_role("checkbox", name="Show the boxes").check()  # drawn around the grippers
        assert wait_for(lambda: len(app._grip_box_handles) == 2 and all(h.visible for h in app._grip_box_handles.values()), 10)
        np.testing.assert_allclose(app._grip_box_handles["left"].dimensions, app.grips.box("left")[1])
        # the right box moved sideways off the object: the panel says so, and it is not saved
        choose(page, "Grip", "right")
        assert wait_for(lambda: app._grip_name.value == "right", 10)
        size_x = page.get_by_label("size x (mm)")
        assert wait_for(lambda: size_x.input_value() == "32", 10), size_x.input_value()  # the right box shown
        centre_x = page.get_by_label("centre x (mm)")
        centre_x.fill("100")
        centre_x.press("Tab")
        page.get_by_text("its box selects no node").wait_for(timeout=10000)
        out = tmp_path / "picked.yaml"
        inputs = page.locator("input")
        file_field = next(inputs.nth(i) for i in range(inputs.count())
                          if inputs.nth(i).input_value() == f"{app.scene.name}_grips.yaml")
        file_field.fill(str(out))
        file_field.press("Tab")
        page.get_by_role("button", name="Save scene file").click()
        page.get_by_text("cannot save the grips").wait_for(timeout=10000)
        assert not out.exists()
        centre_x.fill("0")
        centre_x.press("Tab")
        page.get_by_text(f"left: {len(left)} nodes · right: 32 nodes").wait_for(timeout=10000)
        page.get_by_role("button", name="Save scene file").click()
        page.get_by_text(f"saved {out}").wait_for(timeout=20000)
        loaded = scenes.load_scene(out)  # the scene file holds the picked grips
        held = dict(zip(loaded.core.grip_names(), loaded.core.grip_node_sets()))
        np.testing.assert_array_equal(np.sort(held["left"]), left)
        assert len(held["right"]) == 32
        assert not errors, errors
    finally:  # the module's later tests see the grips as they were
        app._grip_boxes_on.value = False
        app.grips = GripEditor(app.scene)
        app._show_grip(app._grip_name.value)
        page.get_by_role("tab", name="Shape").click()


def test_optimizer_choice_from_the_panel(browser_app):
    app, page, client, errors = browser_app
    session = app.session
    choose(page, "Optimizer", "L-BFGS")
    assert wait_for(lambda: session.method == "lbfgs" and not session.switching, 20)
    assert session.error_message is None
    assert wait_for(lambda: session.state().iterations > 0, 20)
    assert not errors, errors
    session.clear()  # nothing left running for the tests after this one


def test_frame_page_offers_no_centerline_mode(browser):
    # the last test of the module: the bar's page, still rendering, and its controller, still
    # optimizing, would share the two cores with this page's start (a slow machine timed out)
    for context in browser.contexts:
        for other in context.pages:
            other.close()
    app = GuiApp(scenes.yumi_frame(), port=0).start()
    try:
        page, client, errors = open_page(browser, app)
        page.get_by_text("drag a point of the object").wait_for(timeout=10000)
        assert page.get_by_text("centre-line").count() == 0  # neither in the text nor as a mode
        page.get_by_role("combobox", name="Mode").click()
        assert page.get_by_role("option").all_inner_texts() == ["Node targets"]
        assert not errors, errors
    finally:
        app.close()
