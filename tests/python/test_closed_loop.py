"""The closed loop (pliant.calibrate.ClosedLoop): observations of the "real" object, made by pliant
with another Young's modulus than the model's, fed while the controller runs; the model is refitted,
the controller re-solves and re-targets, and the real object then meets the target."""

import time

import numpy as np
import pytest

from pliant import calibrate, control, scenes
from pliant.gui import ShapingSession

REAL_E = 30e3  # the model assumes 50 kPa


def softer(parameters, youngs_modulus=REAL_E):
    material = parameters.material
    material.youngs_modulus = youngs_modulus
    parameters.material = material
    return parameters


def top_middle_node(scene):
    X = scene.mesh.rest_positions
    centre = 0.5 * (X.min(axis=0) + X.max(axis=0))
    return scene.nearest_node([centre[0], centre[1], X[:, 2].max()])  # the middle of the bar's top


def wait_until(condition, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def track(real, ctl, timeout=60.0):
    """Move the real bar along the published path (as the real one is moved by the robot) until
    the controller settles; the final published state."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        settled = ctl.settled
        state = ctl.state
        if state.theta.size and np.any(state.theta != real.theta):
            assert real.follow(state.theta).reached
        if settled and np.array_equal(state.theta, real.theta):
            return state
        time.sleep(0.002)
    raise AssertionError("the controller did not settle")


def measure(real, markers):
    x = real.positions
    return np.array([m.position(x) for m in markers])


def closed_loop_case(offset, real_e=REAL_E):
    """The model (50 kPa), a "real" twin of softer foam (the same robot and grips), the bar's
    top-middle node and its target moved by `offset` (m), 20 markers, a controller on the model
    and a ClosedLoop fitting E on it."""
    model = scenes.yumi_bar()
    real = model.core.twin()
    assert real.set_parameters(softer(model.core.parameters, real_e)).converged
    node = top_middle_node(model)
    target = model.positions[node] + np.asarray(offset, dtype=np.float64)
    markers = calibrate.surface_markers(model.mesh, 20, seed=1)
    ctl = control.Controller(model)
    return model, real, node, target, markers, ctl, calibrate.ClosedLoop(ctl, fit=("E",))


def test_observations_of_the_real_object_correct_the_model_and_the_real_object_meets_the_target():
    # the middle of the bar moved sideways: a lift would press the bar between the grippers, where
    # it can bow up or down, and which way the softer real bar goes depends on the path the
    # controller took (see the next test)
    real_e = 15e3
    model, real, node, target, markers, ctl, loop = closed_loop_case([0.0, 0.04, 0.0], real_e)
    with ctl:
        ctl.set_target(node, target)
        before = track(real, ctl)  # the real bar moved along with the robot
        assert before.status_text == "converged" and before.parameters_version == 0
        real_miss = np.linalg.norm(real.positions[node] - target)
        assert real_miss > 2e-3  # the model's answer misses on the real foam

        result = loop.observe(before.theta, markers, measure(real, markers))
        assert result.values["youngs_modulus"] == pytest.approx(real_e, rel=5e-3)
        assert ctl.parameters_staged == 1
        assert loop.parameters.material.youngs_modulus == result.values["youngs_modulus"]
        assert wait_until(lambda: ctl.state.parameters_version == 1, 30.0)  # applied between iterations
        after = track(real, ctl)
        assert after.parameters_version == 1 and after.parameters_error == "", after.parameters_error
        assert after.status_text == "converged"
        assert np.max(np.abs(after.theta - before.theta)) > 1e-3  # the robot made up for the softer foam
        assert np.linalg.norm(real.positions[node] - target) < 0.25 * real_miss
        assert np.linalg.norm(real.positions[node] - target) < 1.5e-3

        # bad observations are refused before anything is fitted or kept
        for theta, measured, why in ((np.full(14, np.nan), measure(real, markers), "theta"),
                                     (after.theta, measure(real, markers)[:5], "measured")):
            with pytest.raises(ValueError, match=why):
                loop.observe(theta, markers, measured)
        assert len(loop.poses) == 1 and len(loop.results) == 1
        bad = model.core.parameters
        bad.grip_offsets = bad.grip_offsets[:1]
        with pytest.raises(ValueError, match="grip offsets"):
            ctl.set_parameters(bad)
    with pytest.raises(ValueError, match="unknown parameter"):
        calibrate.ClosedLoop(ctl, fit=("stiffness of the moon",))


def test_the_model_takes_the_branch_the_real_object_was_observed_on():
    # a 3 cm lift of the bar's middle: the model's bar bows up to it, the softer real bar (moved
    # along the same joint path) may bow down instead, 25 mm lower. The fit reproduces the
    # markers on the real bar's branch, and the controller takes that equilibrium with the
    # parameters: the model then agrees with the real bar, whichever branch that is on
    model, real, node, target, markers, ctl, loop = closed_loop_case([0.0, 0.0, 0.03])
    with ctl:
        ctl.set_target(node, target)
        before = track(real, ctl)
        result = loop.observe(before.theta, markers, measure(real, markers))
        assert result.rms_mm < 1e-3
        assert np.max(np.abs(result.equilibria[-1] - real.positions.reshape(-1))) < 1e-5
        assert wait_until(lambda: ctl.state.parameters_version == 1, 30.0)
        state = ctl.state
        if not np.array_equal(state.theta, real.theta):  # the robot moved on since
            assert real.follow(state.theta).reached
        assert np.max(np.abs(state.x - real.positions)) < 1e-4
        # then it settles: on the target if moving there flips the bar, else on this branch,
        # saying so (it used to go on for ever, snapping between the two)
        after = track(real, ctl)
        assert after.status_text in ("converged", "best reachable (another equilibrium branch)"), after.status_text
        if after.status_text != "converged":
            assert after.active_constraint == control.ActiveConstraint.BRANCH
        assert np.max(np.abs(after.x - real.positions)) < 1e-4
        # a state of the wrong size is refused before anything is staged
        with pytest.raises(ValueError, match="observed_x"):
            ctl.set_parameters(loop.parameters, observed=(state.theta, state.x[:10]))
        with pytest.raises(ValueError, match="not finite"):
            ctl.set_parameters(loop.parameters, observed=(np.full(14, np.nan), state.x))
        assert ctl.parameters_staged == 1


def test_the_shaping_session_takes_fitted_parameters_while_its_controller_runs():
    scene = scenes.yumi_bar()
    real = scene.core.twin()
    assert real.set_parameters(softer(scene.core.parameters)).converged
    session = ShapingSession(scene)
    try:
        assert session.state().theta.size == 14
        loop = calibrate.ClosedLoop(session, fit="E")  # its scene made by the running controller's thread
        markers = calibrate.surface_markers(scene.mesh, 12, seed=2)
        theta = session.state().theta
        result = loop.observe(theta, markers, measure(real, markers))
        assert result.values["youngs_modulus"] == pytest.approx(REAL_E, rel=5e-3)
        assert wait_until(lambda: session.state().parameters_version == 1, 30.0)
        state = session.state()
        assert state.parameters_version == 1, state.parameters_error
        assert np.max(np.abs(state.x - real.positions)) < 1e-4  # the model now sags like the real bar
        session.set_method("lbfgs")  # a new controller keeps the fitted model
        assert wait_until(lambda: not session.switching, 30.0)
        assert session.published_twin().parameters.material.youngs_modulus == pytest.approx(REAL_E, rel=5e-3)
    finally:
        session.close()


def test_the_gui_says_the_model_was_corrected():
    from pliant.gui.app import GuiApp

    scene = scenes.yumi_bar()
    real = scene.core.twin()
    assert real.set_parameters(softer(scene.core.parameters)).converged
    app = GuiApp(scene, port=0).start()
    try:
        assert "model corrected" not in app._status_text(app.session.state())
        loop = calibrate.ClosedLoop(app.session, fit="E")
        markers = calibrate.surface_markers(scene.mesh, 12, seed=2)
        loop.observe(app.session.state().theta, markers, measure(real, markers))
        assert wait_until(lambda: app.session.state().parameters_version == 1, 30.0)
        assert "model corrected 1× from observations: E 30.00 kPa" in app._status_text(app.session.state())
    finally:
        app.close()
