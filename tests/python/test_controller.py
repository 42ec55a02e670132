"""The interactive controller: a C++ thread optimizing while Python changes targets."""

import threading
import time

import numpy as np
import pytest

import pliant
from pliant import control
from pliant.scenes import s_curve


@pytest.fixture()
def scene():
    return pliant.scenes.yumi_bar()


def test_targets_changed_from_another_thread_while_running(scene):
    node = scene.nearest_node(scene.positions.mean(axis=0))
    start = scene.positions[node].copy()
    ctl = control.Controller(scene)
    seen = []
    with ctl:
        stop = threading.Event()

        def watch():  # sample the published state while the optimizer runs
            while not stop.is_set():
                seen.append(ctl.state.theta.copy())
                time.sleep(0.002)

        def drag():  # a user dragging the target upward in small steps
            for k in range(1, 21):
                ctl.set_target(node, start + [0.0, 0.0, 0.0015 * k])
                time.sleep(0.01)

        watcher = threading.Thread(target=watch)
        dragger = threading.Thread(target=drag)
        watcher.start()
        dragger.start()
        dragger.join(timeout=30.0)
        assert not dragger.is_alive(), "the dragging thread hangs"
        assert ctl.wait_settled(10.0)
        stop.set()
        watcher.join(timeout=30.0)
        assert not watcher.is_alive(), "the watching thread hangs"
        state = ctl.state
    assert state.error < 1e-4  # 0.1 mm
    np.testing.assert_allclose(state.x[node], start + [0, 0, 0.03], atol=1e-4)
    assert state.target_version >= 20
    lo, hi = scene.robot.lower_limits, scene.robot.upper_limits
    assert seen and all(np.all(t >= lo) and np.all(t <= hi) for t in seen)
    h = ctl.history()
    assert h.shape[1] == 3 and len(h) >= state.iterations // 2
    assert np.all(np.diff(h[:, 0]) >= 0)


def test_clear_remove_and_centerline(scene):
    ctl = control.Controller(scene, centerline=True, method="gauss_newton")
    rest = ctl.centerline.rest_centers
    curve = rest.copy()
    curve[:, 2] += 0.01 * np.sin(np.linspace(0, np.pi, len(rest)))  # a gentle arch
    with ctl:
        ctl.set_centerline(curve)
        assert ctl.wait_settled(10.0)
        arch_error = ctl.state.error
        ctl.set_target(5, scene.positions[5] + [0, 0, 0.005])
        assert set(ctl.targets) == {5}
        assert ctl.remove_target(5) and not ctl.remove_target(5)
        assert ctl.targets == {}
        ctl.set_centerline(np.zeros((0, 3)))
        ctl.clear_targets()
        assert ctl.wait_settled(10.0)
        assert np.isnan(ctl.state.error)  # no targets left
    assert arch_error < 2e-3


def test_the_thread_evaluates_its_own_copies_of_the_terms(scene):
    """Terms handed to a controller stay usable from Python while it runs: its thread gets its
    own copies of C++ terms (the collision barrier keeps a forward-kinematics workspace), and
    ``ctl.centerline`` is a copy of its centre-line term that mirrors the curve set."""
    collisions = scene.collision_barrier()
    ctl = control.Controller(scene, centerline=True, collisions=False, terms=[collisions])
    rest = ctl.centerline.rest_centers
    curve = rest.copy()
    curve[:, 2] += 0.01 * np.sin(np.linspace(0, np.pi, len(rest)))
    x = scene.positions.reshape(-1)
    theta = scene.theta.copy()
    expected = collisions.value(x, theta)
    with ctl:
        ctl.set_centerline(curve)
        while not ctl.settled and ctl.running:  # Python evaluates its terms while the thread does
            assert collisions.value(x, theta) == expected
            ctl.centerline.centers(scene.mesh.rest_positions)
            ctl.wait_settled(0.01)
        assert ctl.wait_settled(10.0)
        reference = scene.centerline_target()
        reference.set_curve(curve)
        np.testing.assert_array_equal(ctl.centerline.station_targets, reference.station_targets)
        ctl.set_centerline(np.zeros((0, 3)))
        assert not ctl.centerline.has_curve
        assert ctl.wait_settled(10.0)


def test_bad_input_and_lifecycle(scene):
    ctl = control.Controller(scene)
    with pytest.raises(IndexError):
        ctl.set_target(100_000, [0, 0, 0])
    with pytest.raises(ValueError, match="not finite"):
        ctl.set_target(3, [np.nan, 0, 0])
    with pytest.raises(ValueError, match="no centre-line"):
        ctl.set_centerline(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="Ipopt cannot run step by step"):
        control.Controller(scene, method="ipopt")
    ctl.start()
    ctl.start()  # idempotent
    assert ctl.running
    ctl.stop()
    ctl.stop()
    assert not ctl.running
    ctl.start()  # restartable
    ctl.set_target(3, scene.positions[3] + [0, 0.002, 0])
    assert ctl.wait_settled(10.0)
    ctl.stop()


def test_python_user_term_runs_in_the_controller_thread(scene):
    class KeepHeight(control.UserTerm):
        """Keep the bar's mean height where it is: 1/2 (mean z - z0)^2."""

        def __init__(self, z0):
            super().__init__("keep_height", True)
            self.z0, self.calls = z0, 0

        def value(self, x, theta):
            self.calls += 1
            return 0.5 * float(x[2::3].mean() - self.z0) ** 2

        def gradient(self, x, theta):
            g = np.zeros_like(x)
            g[2::3] = (x[2::3].mean() - self.z0) / (len(x) // 3)
            return g, np.zeros_like(theta)

    term = KeepHeight(float(scene.positions[:, 2].mean()))
    term.weight = 10.0
    ctl = control.Controller(scene, terms=[term])
    with ctl:
        ctl.set_target(0, scene.positions[0] + [0, 0, 0.002])
        assert ctl.wait_settled(10.0)
    assert term.calls > 0


def test_published_joints_are_a_path_yumi_can_follow(scene):
    """The Fig. 5 S from the reference pose: before, the joints jumped at up to 980 deg/s."""
    ctl = control.Controller(scene, centerline=True)
    lim = ctl.path_limits
    # the streamer's defaults: 30 % of YuMi's hardware limits (180 / 400 deg/s), reached in 0.5 s
    np.testing.assert_allclose(lim.max_velocity, control.DEFAULT_VELOCITY_SCALE * scene.robot.velocity_limits)
    np.testing.assert_allclose(lim.max_acceleration, lim.max_velocity / control.DEFAULT_RAMP_TIME)
    samples = []
    with ctl:
        ctl.set_centerline(s_curve(ctl.centerline))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 20 and not (ctl.settled and len(samples) > 10):
            s = ctl.state
            samples.append((s.time, s.theta.copy(), s.status))
            time.sleep(0.003)
        final = ctl.state
    times = np.array([t for t, _, _ in samples])
    thetas = np.array([q for _, q, _ in samples])
    keep = np.concatenate([[True], np.diff(times) > 0])
    v = np.diff(thetas[keep], axis=0) / np.diff(times[keep])[:, None]
    assert np.max(np.abs(v) / lim.max_velocity) <= 1.0 + 1e-9
    assert np.max(np.abs(v) / lim.max_velocity) > 0.5  # and it moved briskly
    assert final.status == control.ControlStatus.BEST_REACHABLE  # the S is met to about 0.9 mm
    # with spheres fitted to the real link meshes, the left gripper ends within the barrier's
    # 1 cm of its own forearm: the wrist bend is what limits the S
    assert final.status_text == "best reachable (reach)"
    assert 0.5e-3 < final.error < 1.5e-3
    assert control.ControlStatus.WORKING in {st for _, _, st in samples}


def test_status_words_for_met_and_unreachable_targets(scene):
    node = scene.nearest_node(scene.positions.mean(axis=0))
    with control.Controller(scene) as ctl:
        assert ctl.wait_settled(5.0) and ctl.state.status == control.ControlStatus.IDLE
        assert ctl.state.status_text == "idle"
        ctl.set_target(node, scene.positions[node] + [0.0, 0.0, 0.01])
        assert ctl.wait_settled(20.0)
        assert ctl.state.status_text == "converged" and ctl.state.error < 5e-4
        ctl.set_target(node, scene.positions[node] + [0.0, 0.0, 1.0])  # a metre up: out of reach
        # the grippers end pressed together; along the union of the fitted gripper spheres the
        # optimizer creeps by micrometres (for about 30 s more) until the stall rule stops it
        assert ctl.wait_settled(60.0)
        st = ctl.state
        assert st.status == control.ControlStatus.BEST_REACHABLE and st.error > 0.01, st.status_text
        assert st.active_constraint != control.ActiveConstraint.NONE and st.status_text.startswith("best reachable (")


def test_wait_settled_raises_for_a_dead_thread_and_is_false_when_not_running(scene):
    class Broken(control.UserTerm):
        def __init__(self):
            super().__init__("broken", True)

        def value(self, x, theta):
            raise RuntimeError("this term is broken")

        def gradient(self, x, theta):
            raise RuntimeError("this term is broken")

    ctl = control.Controller(scene)
    t0 = time.monotonic()
    assert not ctl.wait_settled(5.0)  # not started: False at once, no exception
    assert time.monotonic() - t0 < 1.0 and ctl.error is None
    bad = control.Controller(scene, terms=[Broken()])
    target = scene.positions[3] + [0, 0, 0.01]  # read before the thread runs on the scene
    bad.start()
    bad.set_target(3, target)
    t0 = time.monotonic()
    with pytest.raises(control.ControllerFailed, match="this term is broken"):
        bad.wait_settled(10.0)
    assert time.monotonic() - t0 < 5.0  # raised when the thread died, not at the timeout
    assert bad.state.status == control.ControlStatus.FAILED and "broken" in bad.state.status_text
    assert not bad.running and "this term is broken" in bad.error
    with pytest.raises(control.ControllerFailed, match="broken"):
        bad.wait_settled(1.0)  # again, later: still the thread's error, never a plain False
    with pytest.raises(control.ControllerFailed, match="broken"):
        bad.stop()
    # a controller that ran and was stopped without error: False, not an exception
    with control.Controller(scene) as ok:
        assert ok.wait_settled(10.0)
    assert not ok.wait_settled(0.5)


def test_bad_controller_options_are_named(scene):
    lim = control.path_limits(scene.robot)
    lim.max_velocity = -lim.max_velocity
    with pytest.raises(ValueError, match="max_velocity of joint 'yumi_joint_1_l'"):
        control.Controller(scene, path_limits=lim)
    with pytest.raises(ValueError, match="lead_time"):
        control.Controller(scene, lead_time=0.0)
    with pytest.raises(ValueError, match="regularization"):
        control.Controller(scene, regularization=-1.0)
    with control.Controller(scene) as ctl:
        with pytest.raises(ValueError, match="outside the limits"):
            ctl.restore(np.full(14, 10.0), scene.positions)
        with pytest.raises(ValueError, match="size"):
            ctl.restore(scene.theta, scene.positions[:10])
        assert ctl.targets == {}


def test_two_equilibria_of_one_configuration_as_in_fig8(scene):
    """Grippers 40 mm closer than the bar's length: it buckles down (reached from the reference
    by continuation) or up, two stable equilibria at the same joint angles."""
    R = scene.robot
    links = [R.GRASP_LINKS["left"], R.GRASP_LINKS["right"]]
    poses = R.forward_kinematics(scene.theta)
    TL, TR = poses[R.link_index(links[0])].copy(), poses[R.link_index(links[1])].copy()
    u = (TR[:3, 3] - TL[:3, 3]) / np.linalg.norm(TR[:3, 3] - TL[:3, 3])
    TL[:3, 3] += 0.02 * u
    TR[:3, 3] -= 0.02 * u
    ik = R.inverse_kinematics({links[0]: TL, links[1]: TR}, q0=scene.theta)
    assert ik.success
    x0 = scene.positions.copy()
    assert scene.core.solve(ik.q).converged
    mid = scene.nearest_node(scene.centerline_target().rest_centers[len(scene.centerline_target().rest_centers) // 2])
    eq = scene.core.find_equilibria()
    assert len(eq) >= 2
    sag = [e.x[mid, 2] - x0[mid, 2] for e in eq]
    assert sag[0] < -0.02 and max(sag[1:]) > 0.02  # down first (the one reached), and up
    assert all(e.margin > 0 for e in eq)
    up = eq[int(np.argmax(sag))]
    assert up.energy > eq[0].energy  # gravity favours the one hanging down
    np.testing.assert_allclose(scene.positions, eq[0].x)  # the scene stayed where it was


def test_bad_curves_are_refused_and_change_nothing(scene):
    ctl = control.Controller(scene, centerline=True)
    good = ctl.centerline.rest_centers + [0.0, 0.0, 0.01]
    with ctl:
        ctl.set_centerline(good)
        assert ctl.wait_settled(20.0)
        before = ctl.state
        for bad, why in ((np.zeros((1, 3)), "at least 2 points"), (np.full((3, 3), np.nan), "non-finite"),
                         (np.zeros((5, 3)), "coincide")):
            with pytest.raises(ValueError, match=why):
                ctl.set_centerline(bad)
        assert ctl.wait_settled(5.0)
        after = ctl.state
    assert after.target_version == before.target_version  # nothing was staged
    np.testing.assert_allclose(after.theta, before.theta)


def test_a_settled_restore_shows_what_blocked_it(scene):
    # undo of a state settled blocked on the path's branch says so again (it said only "reach"
    # before, so the status differed from the one seen); without the flag it is plain reach
    node = scene.nearest_node(scene.positions.mean(axis=0))
    theta, x = scene.theta.copy(), scene.positions.copy()
    far = scene.positions[node] + [0.8, 0.0, 0.0]
    for blocked, text, active in ((True, "best reachable (another equilibrium branch)", control.ActiveConstraint.BRANCH),
                                  (False, "best reachable (reach)", control.ActiveConstraint.REACH)):
        ctl = control.Controller(scene)
        ctl.restore(theta, x, {node: far}, settled=True, branch_blocked=blocked)
        with ctl:
            assert ctl.wait_settled(30.0)
            st = ctl.state
        assert (st.status_text, st.branch_blocked, st.active_constraint) == (text, blocked, active)
        np.testing.assert_array_equal(st.theta, theta)  # shown as it was: no optimizer step


def test_an_edit_staged_with_a_settled_restore_is_optimized_for(scene):
    # undo of a settled state, then at once a new target: if the thread takes both together it
    # must optimize for the target, not show the restored state as settled on it (staged before
    # start(), the thread takes them together for sure)
    node = scene.nearest_node(scene.positions.mean(axis=0))
    theta, x = scene.theta.copy(), scene.positions.copy()
    goal = scene.positions[node] + [0.0, 0.0, 0.02]
    ctl = control.Controller(scene)
    ctl.restore(theta, x, {}, settled=True)
    ctl.set_target(node, goal)
    with ctl:
        assert ctl.wait_settled(30.0)
        st = ctl.state
        assert st.status_text == "converged" and st.error < 5e-4, (st.status_text, st.error)
