"""Shape control on the default YuMi + bar scene: sensitivities, objectives, optimizers."""

import time

import numpy as np
import pytest

import pliant
from conftest import gmsh_bar, jittered_bar
from pliant import control


@pytest.fixture(scope="module")
def scene():
    return pliant.scenes.yumi_bar()


@pytest.fixture(scope="module")
def bent_theta(scene):
    return scene.theta0 + np.random.default_rng(3).uniform(-0.2, 0.2, 14)


def column_errors(S, F):
    return np.linalg.norm(S - F, axis=0) / np.linalg.norm(F, axis=0)


@pytest.mark.parametrize("where", ["theta0", "bent"])
def test_sensitivity_matches_central_differences(scene, bent_theta, where):
    theta = scene.theta0 if where == "theta0" else bent_theta
    assert scene.solve(theta).converged
    S = scene.sensitivity()
    F = scene.core.finite_difference_sensitivity(1e-6)
    assert S.shape == (3 * scene.mesh.num_nodes, 14)
    assert np.max(column_errors(S, F)) < 1e-5
    np.testing.assert_array_equal(scene.theta, theta)  # the FD reference restores the state


def test_path_derivatives_give_the_equilibrium_along_a_joint_direction(scene, bent_theta):
    """The second-order start of every trial solve: x(theta + t d) = x + t v + t^2/2 a + O(t^3),
    so halving the step cuts the first-order prediction's error by 4 and the second-order one's by 8."""
    assert scene.solve(bent_theta).converged
    x = scene.positions.ravel().copy()
    d = np.random.default_rng(5).uniform(-0.05, 0.05, 14)
    errors = []
    for step in (d, 0.5 * d):
        scene.core.set_state(bent_theta, x.reshape(-1, 3))
        v, a = scene.core.path_derivatives(step)
        np.testing.assert_allclose(v, scene.sensitivity() @ step, rtol=0, atol=1e-12 * np.abs(v).max())
        assert scene.solve(bent_theta + step).converged
        moved = scene.positions.ravel() - x
        errors.append((np.abs(moved - v).max(), np.abs(moved - v - 0.5 * a).max()))
    (first, second), (first_half, second_half) = errors
    assert second < 0.25 * first, errors
    assert 3.0 < first / first_half < 5.0 and second / second_half > 6.0, errors
    with pytest.raises(ValueError, match="dtheta"):
        scene.core.path_derivatives(np.full(14, np.nan))


def test_an_accepted_trial_can_adopt_the_factorization_of_its_last_newton_step(scene, bent_theta):
    """What Levenberg-Marquardt does at each accepted step, from Python: the trial's solve defers
    the factorization at its solution, check_stable(adopt=True) takes the one Newton made before its
    last step (no factorization), and once adoption is no longer accepted the exact one is made."""
    core, solver = scene.core, scene.core.solver
    assert scene.solve(bent_theta).converged
    exact_before = scene.sensitivity()
    solver.accept_adopted = True
    try:
        step = np.random.default_rng(8).uniform(-0.02, 0.02, 14)
        assert core.solve_trial(bent_theta + step).converged
        made = core.factorizations
        assert core.check_stable(adopt=True)
        assert core.factorizations == made
        assert solver.factorization_adopted
        assert 0.0 < solver.last_adoption_contraction <= solver.options.adopt_contraction
        adopted = scene.sensitivity()
    finally:
        solver.accept_adopted = False
    exact = scene.sensitivity()  # factorizes at the solution now
    assert core.factorizations == made + 1 and not solver.factorization_adopted
    error = np.linalg.norm(adopted - exact) / np.linalg.norm(exact)
    assert 0.0 < error < 1e-2, error
    assert np.linalg.norm(exact - exact_before) > 0.0  # another state
    options = solver.options
    options.adopt_contraction = 1.0
    with pytest.raises(ValueError, match="adopt_contraction"):
        solver.options = options


def test_default_scene_holds_the_bar(scene):
    scene.solve(scene.theta0)
    report = scene.validate()
    assert report.ok, str(report)
    assert report.max_grip_distance < 1e-5
    assert scene.mesh.num_tets == 1458
    assert len(scene.core.grip_node_sets()) == 2 and all(len(g) == 32 for g in scene.core.grip_node_sets())


def central_gradient(f, v, h, components):
    """Central differences of the scalar f at v for the given components."""
    out = np.zeros(len(components))
    for n, i in enumerate(components):
        e = np.zeros(v.size)
        e[i] = h
        out[n] = (f(v + e) - f(v - e)) / (2 * h)
    return out


def central_jacobian(g, v, h):
    """Central differences of the vector function g at v: column i is dg/dv_i."""
    cols = []
    for i in range(v.size):
        e = np.zeros(v.size)
        e[i] = h
        cols.append((np.asarray(g(v + e)) - np.asarray(g(v - e))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.fixture(scope="module")
def near_limits(scene, bent_theta):
    """bent_theta with four joints within the default barrier's 0.1 rad of a limit: two near
    the lower, two near the upper, on the barrier's cubic start and on its quadratic part."""
    lo, hi = scene.robot.lower_limits, scene.robot.upper_limits
    theta = bent_theta.copy()
    theta[1], theta[4] = lo[1] + 0.07, lo[4] + 0.02
    theta[8], theta[11] = hi[8] - 0.03, hi[11] - 0.08
    return theta


def expect_term_derivatives_match(term, x, theta, rng, h=1e-6):
    """Value, theta-gradient (all components) and x-gradient (every component where it is
    non-zero plus a random sample of the rest) against central differences, the term asserted
    active first."""
    assert term.value(x, theta) != 0, f"{term.name} is not active here"
    gx, gt = term.gradients(x, theta)
    assert np.any(gt != 0) or np.any(gx != 0), f"{term.name}: zero gradient"
    fd = central_gradient(lambda q: term.value(x, q), theta, h, range(theta.size))
    np.testing.assert_allclose(gt, fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(fd).max()), err_msg=term.name)
    if term.depends_on_x:
        active = np.flatnonzero(gx)
        assert active.size > 0, f"{term.name}: zero x-gradient"
        comps = np.r_[rng.choice(active, min(40, active.size), replace=False), rng.choice(x.size, 20, replace=False)]
        fd = central_gradient(lambda y: term.value(y, theta), x, h, comps)
        np.testing.assert_allclose(gx[comps], fd, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(fd).max()), err_msg=term.name)
    if term.num_residuals:
        r = term.residuals(x, theta)
        assert 0.5 * r @ r == pytest.approx(term.value(x, theta), rel=1e-12)
        S = rng.normal(size=(x.size, theta.size))  # any dx/dtheta: J = dr/dx S + dr/dtheta
        J = term.residual_jacobian(x, theta, S)
        assert np.any(J != 0)
        fd = central_jacobian(lambda q: term.residuals(x + S @ (q - theta), q), theta, h)
        np.testing.assert_allclose(J, fd, atol=1e-6 * max(1.0, np.abs(fd).max()), err_msg=term.name)


def test_objective_terms_match_finite_differences(scene, bent_theta, near_limits):
    rng = np.random.default_rng(5)
    scene.solve(bent_theta)
    x = scene.positions.reshape(-1)
    theta = scene.theta.copy()
    centre = scene.centerline_target()
    centre.set_curve(np.array([[0.45, 0.2, 0.3], [0.45, 0.0, 0.4], [0.45, -0.2, 0.3]]))
    nodes = [3, 100, 300]
    for term in (scene.node_targets(nodes, x.reshape(-1, 3)[nodes] + 0.01, weight=2.0), centre,
                 control.Smoothness(scene.theta0, 3.0)):
        expect_term_derivatives_match(term, x, theta, rng)
    limits = scene.joint_limit_barrier()  # the default barrier, active at the four joints near a limit
    gt = limits.gradients(x, near_limits)[1]
    assert set(np.flatnonzero(gt)) == {1, 4, 8, 11}
    assert gt[1] < 0 and gt[4] < 0 and gt[8] > 0 and gt[11] > 0  # each pushes away from its limit
    expect_term_derivatives_match(limits, x, near_limits, rng)
    # theta-linear constraints: its Hessian is exact
    H = limits.theta_hessian(near_limits)
    assert np.all(np.diag(H)[[1, 4, 8, 11]] > 0)
    fd = central_jacobian(lambda q: limits.gradients(x, q)[1], near_limits, 1e-6)
    np.testing.assert_allclose(H, fd, atol=1e-6 * np.abs(fd).max())


def test_collision_barrier_changed_in_place_takes_effect_at_once(scene, bent_theta):
    # the term keeps its active pairs for the last joint angles: a barrier edited through the
    # binding (term.barrier is the term's own) must not be answered from them
    term = scene.collision_barrier(control.Barrier(10.0, 0.002, 0.001))
    x = np.zeros(3 * scene.mesh.num_nodes)
    d = scene.robot.collision_distances(bent_theta)
    assert d.min() > 0.005  # no pair within the 2 mm activation: inactive
    assert term.value(x, bent_theta) == 0.0
    term.barrier.activation, term.barrier.smoothing = 0.15, 0.05
    fresh = scene.collision_barrier(control.Barrier(10.0, 0.15, 0.05))
    assert term.value(x, bent_theta) == fresh.value(x, bent_theta) > 0.0
    np.testing.assert_array_equal(term.gradients(x, bent_theta)[1], fresh.gradients(x, bent_theta)[1])


def test_collision_barrier_gradient_and_gauss_newton_hessian(scene, bent_theta):
    """Active for most joints (a wide activation); the theta-Hessian is Gauss-Newton,
    sum_p b''(d_p) grad d_p grad d_p^T, and with the left-out sum_p b'(d_p) hess d_p it is the
    Hessian: both witnessed by differences of the robot's distances alone."""
    rng = np.random.default_rng(6)
    barrier = control.Barrier(10.0, 0.15, 0.05)
    term = scene.collision_barrier(barrier)
    x = np.zeros(3 * scene.mesh.num_nodes)  # the term does not look at x
    theta = bent_theta
    d = scene.robot.collision_distances(theta)
    active = np.flatnonzero(d < barrier.activation)
    assert active.size >= 3
    expect_term_derivatives_match(term, x, theta, rng)
    gt = term.gradients(x, theta)[1]
    # all 14 components are compared, and most are far from zero (the rest are joints whose
    # motion moves no active pair's distance to first order here)
    assert np.count_nonzero(np.abs(gt) > 1e-6 * np.abs(gt).max()) >= 10, gt

    def distances(q):
        return scene.robot.collision_distances(q)[active]

    grad_d = central_jacobian(distances, theta, 1e-6)  # (pairs, 14)
    hess_d = central_jacobian(lambda q: central_jacobian(distances, q, 1e-5), theta, 1e-4)  # (pairs, 14, 14)
    b1 = np.array([barrier.derivative(v) for v in d[active]])
    b2 = np.array([barrier.second_derivative(v) for v in d[active]])
    H = term.theta_hessian(theta)
    assert np.abs(H).max() > 0
    gauss_newton = np.einsum("p,pi,pj->ij", b2, grad_d, grad_d)
    np.testing.assert_allclose(H, gauss_newton, atol=1e-6 * np.abs(gauss_newton).max())
    full = central_jacobian(lambda q: term.gradients(x, q)[1], theta, 1e-6)
    np.testing.assert_allclose(H + np.einsum("p,pij->ij", b1, hess_d), full, atol=1e-4 * np.abs(full).max())
    assert np.linalg.eigvalsh(H).min() >= -1e-9 * np.abs(H).max()


def test_barrier_is_c2():
    b = control.Barrier(7.0, 0.1, 0.02)
    for g in (0.1, 0.08):  # the activation point and the end of the cubic part
        for f in (b.value, b.derivative, b.second_derivative):
            assert f(g - 1e-9) == pytest.approx(f(g + 1e-9), abs=1e-6)
    assert b.value(0.2) == 0 and b.derivative(0.2) == 0
    assert b.second_derivative(0.0) == pytest.approx(7.0)
    g = 0.05
    assert b.derivative(g) == pytest.approx((b.value(g + 1e-7) - b.value(g - 1e-7)) / 2e-7, rel=1e-6)


def test_reduced_gradient_matches_finite_differences(scene, bent_theta):
    scene.solve(bent_theta)
    targets = scene.positions[[10, 200, 400]] + [0.01, -0.02, 0.015]
    obj = scene.objective(scene.node_targets([10, 200, 400], targets))
    theta = scene.theta.copy()
    f, g = control._ctl.reduced_value_and_gradient(scene.core, obj, theta)
    h = 1e-6
    for k in range(14):
        e = np.zeros(14)
        e[k] = h
        fp, _ = control._ctl.reduced_value_and_gradient(scene.core, obj, theta + e)
        fm, _ = control._ctl.reduced_value_and_gradient(scene.core, obj, theta - e)
        assert g[k] == pytest.approx((fp - fm) / (2 * h), rel=1e-4, abs=1e-7)


@pytest.fixture(scope="module")
def reachable(scene):
    """Targets generated by statics at a known theta_true."""
    theta_true = scene.theta0 + np.random.default_rng(1).uniform(-0.15, 0.15, 14)
    assert scene.solve(theta_true).converged
    X = scene.positions.copy()
    nodes = np.arange(0, scene.mesh.num_nodes, 50)
    scene.solve(scene.theta0)
    return nodes, X[nodes]


@pytest.mark.parametrize("method", control.METHODS)
def test_each_optimizer_reaches_a_reachable_target(scene, reachable, method):
    nodes, targets = reachable
    scene.solve(scene.theta0)
    obj = scene.objective(scene.node_targets(nodes, targets, weight=1e4))
    r = control.minimize(scene, obj, scene.theta0, method=method, max_iterations=300, error_tolerance=1e-5)
    assert r.mean_error_mm < 0.5, r.brief_report()
    assert r.status == control.OptimizerStatus.CONVERGED or r.mean_error_mm < 0.05, r.brief_report()
    assert scene.robot.within_limits(r.theta)
    np.testing.assert_array_equal(scene.theta, r.theta)
    np.testing.assert_allclose(scene.positions, r.x)
    assert r.history[0].error > r.history[-1].error and r.statics_solves >= r.iterations


def test_invalid_targets_are_clear_errors(scene):
    with pytest.raises(ValueError, match="not finite"):
        scene.node_targets([5], [[np.nan, 0, 0]])
    with pytest.raises(IndexError, match="outside"):
        scene.node_targets([10_000], [[0, 0, 0]])
    with pytest.raises(ValueError, match="two targets"):
        scene.node_targets([5, 5], np.zeros((2, 3)))
    with pytest.raises(ValueError, match="14 finite"):
        control.minimize(scene, scene.objective(), np.full(14, np.nan))
    with pytest.raises(ValueError, match="unknown optimizer"):
        control.minimize(scene, scene.objective(), method="newton-raphson")
    with pytest.raises(ValueError, match="unknown optimizer option"):
        control.make_options("lbfgs", max_iters=3)


def test_unreachable_target_gives_a_finite_best_effort_within_limits(scene):
    scene.solve(scene.theta0)
    far = scene.positions[[200]] + [2.0, 0.0, 0.0]  # 2 m away
    obj = scene.objective(scene.node_targets([200], far, weight=1.0))
    r = control.minimize(scene, obj, scene.theta0, method="gauss_newton", max_iterations=40)
    assert np.all(np.isfinite(r.theta)) and np.all(np.isfinite(r.x))
    assert scene.robot.within_limits(r.theta)
    assert 1.0 < r.mean_error < 2.0  # moved toward it, cannot reach it
    assert scene.validate().min_volume_ratio > 0


def test_collision_barrier_keeps_the_arms_apart(scene):
    # pull the two gripped ends through each other: the grippers would have to collide
    scene.solve(scene.theta0)
    left = np.asarray(scene.core.grip_node_sets()[0])
    right = np.asarray(scene.core.grip_node_sets()[1])
    x = scene.positions
    mid = 0.5 * (x[left].mean(axis=0) + x[right].mean(axis=0))
    obj = scene.objective(scene.node_targets(np.r_[left, right], np.vstack([np.tile(mid, (len(left), 1)),
                                                                            np.tile(mid, (len(right), 1))]), weight=1e3))
    r = control.minimize(scene, obj, scene.theta0, method="gauss_newton", max_iterations=60)
    report = scene.validate()
    assert report.min_collision_distance > 0, str(report)
    assert np.min(scene.robot.collision_distances(r.theta)) > 0
    assert scene.robot.within_limits(r.theta)


class HeightTerm(control.UserTerm):
    """A user term in Python: w/2 (z_node - z_goal)^2 for one node."""

    def __init__(self, node, z_goal):
        super().__init__("height", True)
        self.node, self.z_goal = node, z_goal

    def value(self, x, theta):
        return 0.5 * (x[3 * self.node + 2] - self.z_goal) ** 2

    def gradient(self, x, theta):
        gx = np.zeros_like(x)
        gx[3 * self.node + 2] = x[3 * self.node + 2] - self.z_goal
        return gx, np.zeros_like(theta)


def test_user_term_written_in_python_is_called_from_cpp(scene):
    scene.solve(scene.theta0)
    node = scene.nearest_node(scene.positions.mean(axis=0))
    z0 = scene.positions[node, 2]
    term = HeightTerm(node, z0 + 0.03)
    term.weight = 100.0
    obj = scene.objective(term)
    x = scene.positions.reshape(-1)
    assert term.name == "height" and obj.value(x, scene.theta) == pytest.approx(100 * 0.5 * 0.03**2, rel=1e-9)
    # with the barriers (least-squares terms: the quasi-Newton methods' structured model), and
    # alone (no least-squares part: the textbook methods)
    bare = scene.objective(term, joint_limits=False, collisions=False, clearance=False)
    assert sum(t.num_residuals for t in bare.terms) == 0
    for o in (obj, bare):
        for method in ("lbfgs", "bfgs"):
            scene.solve(scene.theta0)
            r = control.minimize(scene, o, scene.theta0, method=method, max_iterations=60)
            assert abs(scene.positions[node, 2] - (z0 + 0.03)) < 2e-3, r.brief_report()

    class Broken(control.UserTerm):
        def value(self, x, theta):
            return 0.0

        def gradient(self, x, theta):
            return np.zeros(3), np.zeros(14)  # wrong size

    with pytest.raises(ValueError, match="size of dO/dx"):
        control.minimize(scene, scene.objective(Broken()), method="lbfgs", max_iterations=2)


def test_exported_scene_lets_an_outside_tool_check_equilibrium_and_error(scene, reachable, tmp_path):
    from test_statics import numpy_forces

    nodes, targets = reachable
    scene.solve(scene.theta0)
    obj = scene.objective(scene.node_targets(nodes, targets, weight=1e4))
    r = control.minimize(scene, obj, method="gauss_newton", max_iterations=50)
    path = tmp_path / "scene.npz"
    scene.export(path, obj)
    data = pliant.load_state(path)
    assert data["theta"].shape == (14,) and list(data["joint_names"]) == scene.robot.joint_names
    f = numpy_forces(data)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-6 * scene.validate().weight
    err = np.linalg.norm(data["positions"][data["target_nodes"]] - data["target_positions"], axis=1).mean()
    assert err == pytest.approx(r.mean_error, rel=1e-9, abs=1e-12)
    # the anchors are the gripper points placed by forward kinematics at theta
    poses = scene.robot.forward_kinematics(data["theta"])
    assert np.allclose(data["anchor_targets"], scene.core.grip_targets)
    assert poses.shape[0] == len(scene.robot.link_names)
    scene.export(tmp_path / "scene.vtu", obj)
    assert pliant.io.read_tet_mesh(tmp_path / "scene.vtu").point_data["gripped"].sum() == 64


def test_frame_scene_and_centerline_s_curve():
    frame = pliant.scenes.yumi_frame()
    assert frame.validate().ok, str(frame.validate())
    bar = pliant.scenes.yumi_bar()
    centre = bar.centerline_target()
    assert centre.num_stations == 28
    rest = centre.rest_centers
    s = np.linspace(0, 1, 50)
    p0, p1 = rest[0], rest[-1]
    curve = p0 + np.outer(s, p1 - p0)
    curve[:, 2] += 0.03 * np.sin(2 * np.pi * s)  # S-curve in the vertical plane
    centre.set_curve(curve)
    obj = bar.objective(centre, control.Smoothness(bar.theta0, 0.0))
    r = control.minimize(bar, obj, method="gauss_newton", max_iterations=50)
    assert r.mean_error_mm < 0.5 * r.history[0].error * 1e3, r.brief_report()
    assert bar.validate().ok


@pytest.mark.parametrize("make_mesh", [jittered_bar, gmsh_bar], ids=["jittered", "gmsh"])
def test_centerline_target_on_bars_without_node_layers(make_mesh):
    """Any station count, any tet mesh of the bar: the rest shape lies on its own centre-line
    (the straight axis through the bar's centre, end to end), and the Fig. 5 demo runs."""
    from pliant.bench_control import fig5_case

    scene = pliant.scenes.yumi_bar(mesh=make_mesh())
    X, a = scene.mesh.rest_positions, np.asarray(scene.axis)
    centre = 0.5 * (X.min(axis=0) + X.max(axis=0))  # a box is symmetric about its centre
    s = X @ a
    axis_line = np.array([centre + (s.min() - centre @ a) * a, centre + (s.max() - centre @ a) * a])
    for stations in (7, 20, 28, 41):
        term = scene.centerline_target(stations)
        term.set_curve(axis_line)
        errors = np.asarray(term.target_distances(X.reshape(-1)))
        assert errors.max() < 1e-4, (stations, errors.max())  # below 0.1 mm (in fact ~1e-13 m)
        np.testing.assert_allclose(np.diff(term.rest_arc_lengths), (s.max() - s.min()) / (stations - 1), rtol=1e-9)
    r = fig5_case(scene, "gauss_newton", max_iterations=80)[0]
    assert r.status == control.OptimizerStatus.CONVERGED and r.mean_error_mm < 0.1 * r.history[0].error * 1e3, \
        r.brief_report()


def test_review_regressions(scene):
    """Failure paths found in review: each must leave the scene consistent."""
    import pliant.control as C

    # a stiffness change invalidates the held factorization; the sensitivity follows the new K
    sc = pliant.scenes.yumi_bar()
    springs = [e for e in sc.core.problem.energies if e.name == "anchor_springs"][0]
    springs.set_stiffness(3 * springs.stiffness)
    assert sc.solve(sc.theta0 + 0.02).converged
    S, F = sc.sensitivity(), sc.core.finite_difference_sensitivity(1e-6)
    assert np.max(column_errors(S, F)) < 1e-5
    # a rejected grip leaves nothing behind; solving without grips is a clear error, twice
    mesh = pliant.make_bar(2)
    core = C.ShapeScene(sc.robot.model, mesh, pliant.Material(), np.array([0, 0, -9.81]), 100.0, sc.theta0)
    with pytest.raises(ValueError):
        core.solve(sc.theta0)
    with pytest.raises(ValueError):
        core.solve(sc.theta0)
    with pytest.raises(ValueError, match="already gripped"):
        core.add_grip("g", sc.robot.link_index("gripper_l_grasp"), np.array([0, 1, 5, 5]))
    core.add_grip("g", sc.robot.link_index("gripper_l_grasp"), np.array([0, 1]))
    # set_state rejects a bad state without changing anything
    theta, x = sc.theta.copy(), sc.positions.copy()
    bad = x.copy()
    bad[sc.mesh.tets[0, 0]] += 0.05
    with pytest.raises(ValueError):
        sc.core.set_state(theta, bad)
    with pytest.raises(ValueError):
        sc.core.set_state(np.full(14, np.nan), x)
    np.testing.assert_array_equal(sc.theta, theta)
    np.testing.assert_array_equal(sc.positions, x)
    # Levenberg-Marquardt does not claim convergence when no step can be taken
    opts = pliant.StaticsOptions()
    opts.relative_tolerance = 1e-15  # statics can never converge: every trial fails
    sc.core.solver.options = opts
    obj = sc.objective(sc.node_targets([5], sc.positions[[5]] + 0.01))
    r = control.minimize(sc, obj, method="gauss_newton", max_iterations=3)
    assert r.status != control.OptimizerStatus.CONVERGED
    np.testing.assert_array_equal(sc.theta, theta)


# a deadlock holds the GIL, so only the thread method (which ends the run) can report it
@pytest.mark.timeout(60, method="thread")
def test_dropping_a_running_controller_with_a_python_term_does_not_hang(scene):
    class Slow(control.UserTerm):
        def value(self, x, theta):
            return 0.0

        def gradient(self, x, theta):
            return np.zeros_like(x), np.zeros_like(theta)

    ctl = control.Controller(scene, terms=[Slow()])
    ctl.start()
    ctl.set_target(3, scene.positions[3] + [0, 0, 0.01])
    del ctl  # must stop and join without deadlocking on the GIL


def test_robot_bar_scene_from_any_robot():
    robot = pliant.robots.Robot.from_urdf(str(pliant.data.meshes_dir() / "yumi" / "yumi.urdf"))
    grasp = ("gripper_l_grasp", "gripper_r_grasp")
    scene = pliant.scenes.robot_bar(robot, grasp, pliant.robots.YUMI_REFERENCE)
    np.testing.assert_allclose(scene.positions, pliant.scenes.yumi_bar().positions, atol=1e-9)
    with pytest.raises(ValueError, match="grasp link 'hand'"):
        pliant.scenes.robot_bar(robot, ("gripper_l_grasp", "hand"), pliant.robots.YUMI_REFERENCE)
    with pytest.raises(ValueError, match="outside the joint limits"):
        pliant.scenes.robot_bar(robot, grasp, pliant.robots.YUMI_REFERENCE + 10.0)
    with pytest.raises(ValueError, match="coincide"):
        pliant.scenes.robot_bar(robot, ("gripper_l_grasp", "gripper_l_grasp"), pliant.robots.YUMI_REFERENCE)


@pytest.fixture(scope="module")
def paper_case():
    """paper_case(case, method) -> OptimizationResult of the paper's cases, each run once per
    module: "fig5" (the bar to the S-shaped centre-line, bench_control.fig5_case) and "fig4"
    (the frame's four corners to their equilibrium at a known configuration)."""
    from pliant.bench_control import fig5_case

    runs = {}

    def run(case, method):
        if (case, method) not in runs:
            if case == "fig5":
                runs[case, method] = fig5_case(pliant.scenes.yumi_bar(), method)[0]
            else:
                frame = pliant.scenes.yumi_frame()
                theta_true = frame.theta0 + np.random.default_rng(4).uniform(-0.15, 0.15, 14)
                frame.solve(theta_true)
                X = frame.positions.copy()
                corners = [frame.nearest_node(X.mean(axis=0) + d) for d in
                           ([0.165, 0.165, 0], [0.165, -0.165, 0], [-0.165, 0.165, 0], [-0.165, -0.165, 0])]
                frame.solve(frame.theta0)
                obj = frame.objective(frame.node_targets(corners, X[corners], weight=1e4))
                runs[case, method] = control.minimize(frame, obj, frame.theta0, method=method, max_iterations=200)
        return runs[case, method]

    return run


def expect_iterations(r, pinned, margin):
    """At most margin x the pinned count: an optimizer that silently gets slower fails."""
    assert r.status == control.OptimizerStatus.CONVERGED, r.brief_report()
    assert r.iterations <= int(margin * pinned), f"{r.iterations} iterations, pinned {pinned}: {r.brief_report()}"


# (case, method): iterations measured when pinned, and the final mean error (mm) then. LM's
# initial damping 2e-4 (was 1e-3, which held its first steps back) took Fig. 5 from 28 to 23; the
# second-order start of each trial solve (StaticsOptions.prediction_order) to 26 and Fig. 4 from
# 10 to 11, as cheaper iterations (equilibria that differ at the statics tolerance, so another path);
# adopting the trial's factorization at accepted steps (StaticsOptions.adopt_contraction), whose
# Jacobian and gradient are then off by 1e-5 to 1e-3, Fig. 5 to 29 (same final error); geodesic
# acceleration (OptimizerOptions.geodesic_acceleration), Fig. 5 to 21 and Fig. 4 to 9.
PINNED_ITERATIONS = {
    ("fig5", "gauss_newton"): (21, 0.9282),
    ("fig4", "gauss_newton"): (9, 0.0),
    ("fig5", "ipopt"): (41, 0.9924),
    ("fig4", "ipopt"): (13, 0.0),
}


@pytest.mark.parametrize("case, method", sorted(PINNED_ITERATIONS))
def test_iteration_counts_of_levenberg_marquardt_and_ipopt_on_the_paper_cases(paper_case, case, method):
    """Within 25 % of the counts pinned, at the same final error (LM's predicted-decrease sign
    error once doubled the Fig. 5 count at the same error, and passed everything else)."""
    pinned, error_mm = PINNED_ITERATIONS[case, method]
    r = paper_case(case, method)
    expect_iterations(r, pinned, 1.25)
    assert r.mean_error_mm <= 1.01 * error_mm + 1e-6, r.brief_report()


# Numeric factorizations of the statics Hessian per outer iteration when pinned (the least is one:
# the Hessian at each accepted equilibrium, for its Jacobian). Newton's factorization at the
# solution serves the Jacobian and the next trial's prediction; a change that makes the
# sensitivity factorize again costs one or two more per iteration (planted: 3.69 -> 5.83 on Fig. 5).
# A trial the step rejects makes none at its solution (3 of Fig. 5's 32 solves: 3.69 -> 3.59), and
# the next trial starts with the current state's factorization, kept aside (3.59 -> 3.48; the
# quasi-Newton methods, which reject more trials, 5.27 -> 4.71 and 5.18 -> 4.68 before their
# structured model, 4.88 since: 161 in 33 iterations, 23 rejected trials; 5.26 without the kept
# factorization, which the solver's own tests catch). With the initial damping 2e-4, fewer and
# longer steps, and Newton's last step taken with the iterate before's factorization where it
# converges (StaticsOptions.final_chord_step): Fig. 5 LM 3.0 (69 in 23), Fig. 4 LM 3.6 (36 in 10),
# BFGS 3.56 (64 in 18), L-BFGS 3.76 (64 in 17). Each trial solve started from the second-order
# prediction of its equilibrium (StaticsOptions.prediction_order = 2), which most trials meet in
# one Newton step: Fig. 5 LM 2.12 (55 in 26), Fig. 4 LM 2.64 (29 in 11), BFGS 2.56 (46 in 18),
# L-BFGS 2.65 (45 in 17). Levenberg-Marquardt's accepted trials keeping the factorization made
# before their last Newton step (StaticsOptions.adopt_contraction) instead of factorizing at the
# solution: Fig. 5 LM 1.52 (44 in 29), Fig. 4 LM 2.18 (24 in 11); the quasi-Newton methods do not
# adopt (their secant pairs would carry its error). Geodesic acceleration takes fewer and longer
# LM steps, whose trials cost about as much each: Fig. 5 1.57 (33 in 21), Fig. 4 2.33 (21 in 9).
PINNED_FACTORIZATIONS_PER_ITERATION = {
    ("fig5", "gauss_newton"): 1.57,
    ("fig4", "gauss_newton"): 2.33,
    ("fig5", "bfgs"): 2.56,
    ("fig5", "lbfgs"): 2.65,
}


def test_geodesic_acceleration_shortens_levenberg_marquardt_on_fig5(paper_case):
    """The same S at the same error in fewer iterations and factorizations than without the
    correction (29 iterations and 44 factorizations when measured)."""
    from pliant.bench_control import fig5_start

    with_it = paper_case("fig5", "gauss_newton")
    bar = pliant.scenes.yumi_bar()
    _, obj = fig5_start(bar)
    without = control.minimize(bar, obj, bar.theta0, method="gauss_newton", geodesic_acceleration=False)
    assert without.status == control.OptimizerStatus.CONVERGED, without.brief_report()
    assert with_it.iterations <= 0.85 * without.iterations, (with_it.brief_report(), without.brief_report())
    assert with_it.factorizations < without.factorizations
    assert abs(with_it.mean_error_mm - without.mean_error_mm) < 1e-3


def test_geodesic_acceleration_ends_the_creep_along_a_curved_valley():
    """Four nodes of the bar to where they were at other joint angles: reachable exactly, but
    Levenberg-Marquardt without the correction creeps along a curved valley of the 14 joints
    (the gain ratio 0.6 at every step, 1-5 % less objective per iteration) and ran out of 200
    iterations; with it, it converges in 20."""
    bar = pliant.scenes.yumi_bar()
    offset = [0.068, 0.201, 0.128, -0.101, 0.072, -0.08, 0.125, -0.058, -0.173, 0.188, 0.095, 0.122, 0.03, 0.141]
    nodes = [253, 426, 86, 199]
    bar.solve(bar.theta0 + np.array(offset))
    targets = bar.positions[nodes].copy()
    bar.solve(bar.theta0)
    obj = bar.objective(bar.node_targets(nodes, targets, weight=1e4))
    r = control.minimize(bar, obj, bar.theta0, method="gauss_newton", max_iterations=60)
    assert r.status == control.OptimizerStatus.CONVERGED, r.brief_report()
    assert r.iterations <= 40 and r.mean_error_mm < 1e-4, r.brief_report()


def test_geodesic_acceleration_options_are_checked():
    o = control.make_options("gauss_newton", geodesic_acceleration=False, max_acceleration_ratio=0.5)
    assert not o.geodesic_acceleration and o.max_acceleration_ratio == 0.5
    assert control.make_options("gauss_newton").geodesic_acceleration
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="max_acceleration_ratio"):
            control.make_options("gauss_newton", max_acceleration_ratio=bad)


@pytest.mark.parametrize("case, method", sorted(PINNED_FACTORIZATIONS_PER_ITERATION))
def test_factorizations_per_iteration_stay_where_they_were(paper_case, case, method):
    r = paper_case(case, method)
    per_iteration = r.factorizations / r.iterations
    assert 1.0 <= per_iteration <= 1.1 * PINNED_FACTORIZATIONS_PER_ITERATION[case, method], r.brief_report()


# The quasi-Newton methods forget what they learnt whenever a step is cut, which makes their counts
# less regular than LM's: the same regression test, with a wider margin. Their structured model
# (Gauss-Newton at each iterate plus a secant model of the rest) took them from 49-50 to 33 on
# Fig. 5 and from 23 to 9 on Fig. 4; the initial damping 2e-4 of that Gauss-Newton part, Fig. 5
# from 33 to 17-18. The second-order start of the trial solves moves the equilibria at the statics
# tolerance, so the path: Fig. 4 took 9 or 11 iterations with it (35 -> 28-30 factorizations).
PINNED_QUASI_NEWTON_ITERATIONS = {
    ("fig5", "bfgs"): 18,
    ("fig4", "bfgs"): 10,
    ("fig5", "lbfgs"): 17,
    ("fig4", "lbfgs"): 10,
}


@pytest.mark.parametrize("case, method", sorted(PINNED_QUASI_NEWTON_ITERATIONS))
def test_iteration_counts_of_bfgs_and_lbfgs_on_the_paper_cases(paper_case, case, method):
    expect_iterations(paper_case(case, method), PINNED_QUASI_NEWTON_ITERATIONS[case, method], 1.5)


@pytest.mark.parametrize("method", ["bfgs", "lbfgs"])
def test_quasi_newton_reaches_levenberg_marquardt_on_fig5_and_fig4(paper_case, method):
    """Near buckling (the Fig. 5 S) both used to stop with LINE_SEARCH_FAILED at 4.5-5.2 mm,
    and L-BFGS ran out of iterations on the Fig. 4 frame. (Their speed is the benchmark's.)"""
    lm, qn = paper_case("fig5", "gauss_newton"), paper_case("fig5", method)
    assert qn.status == control.OptimizerStatus.CONVERGED, qn.brief_report()
    assert qn.mean_error <= 1.01 * lm.mean_error, (qn.brief_report(), lm.brief_report())
    r = paper_case("fig4", method)
    assert r.status == control.OptimizerStatus.CONVERGED and r.mean_error < 1e-6, r.brief_report()


def _grippers_closer(scene, shortening):
    """Joint angles with the two grippers moved shortening/2 toward each other."""
    R = scene.robot
    links = [R.GRASP_LINKS["left"], R.GRASP_LINKS["right"]]
    poses = R.forward_kinematics(scene.theta)
    TL, TR = poses[R.link_index(links[0])].copy(), poses[R.link_index(links[1])].copy()
    u = (TR[:3, 3] - TL[:3, 3]) / np.linalg.norm(TR[:3, 3] - TL[:3, 3])
    TL[:3, 3] += 0.5 * shortening * u
    TR[:3, 3] -= 0.5 * shortening * u
    ik = R.inverse_kinematics({links[0]: TL, links[1]: TR}, q0=scene.theta)
    assert ik.success
    return ik.q


def test_stability_barrier_gradient_matches_finite_differences():
    from pliant._core import control as core

    # differences of 1e-5 rad need equilibria far tighter than the default tolerance: a state that
    # already meets it would not move at all for so small a step
    tight = pliant.StaticsOptions()
    tight.relative_tolerance = 1e-10
    scene = pliant.scenes.yumi_bar(statics=tight)
    q = _grippers_closer(scene, 0.02)
    assert scene.core.solve(q).converged
    x0 = scene.positions.copy()
    margin = scene.core.stability_margin()
    term = scene.stability_barrier(2.0 * margin)  # engaged here
    assert term.active(scene.core.positions.reshape(-1)) and term.margin(x0.reshape(-1)) == pytest.approx(margin)
    obj = scene.objective(term, joint_limits=False, collisions=False)
    f, g = core.reduced_value_and_gradient(scene.core, obj, q)
    assert f > 0 and np.max(np.abs(g)) > 0
    h = 1e-5
    for k in range(14):
        values = []
        for sign in (1, -1):
            scene.core.set_state(q, x0)
            t = q.copy()
            t[k] += sign * h
            values.append(core.reduced_value_and_gradient(scene.core, obj, t)[0])
        fd = (values[0] - values[1]) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=1e-4, abs=1e-9 * np.max(np.abs(g))), k
    scene.core.set_state(q, x0)
    with pytest.raises(ValueError, match="threshold"):
        scene.stability_barrier(-1.0)


def test_stability_barrier_keeps_the_controller_away_from_buckling():
    """Both end faces of the bar pushed 25 mm toward each other: without the barrier the bar is
    compressed into buckling (margin ~1700 1/s^2 from ~7300); with a 4000 threshold the
    controller stops short of the targets and says why."""
    results = {}
    for threshold in (None, 4000.0):
        scene = pliant.scenes.yumi_bar()
        X, axis = scene.positions, scene.axis
        along = (X - X.mean(axis=0)) @ axis
        first, last = np.flatnonzero(along < along.min() + 1e-6), np.flatnonzero(along > along.max() - 1e-6)
        nodes = np.concatenate([first, last])
        targets = X[nodes].copy()
        targets[: len(first)] += 0.025 * axis
        targets[len(first):] -= 0.025 * axis
        with control.Controller(scene, stability_threshold=threshold) as ctl:
            ctl.set_targets(nodes, targets)
            assert ctl.wait_settled(30.0)
            results[threshold] = ctl.state
    free, held = results[None], results[4000.0]
    assert free.status_text == "converged" and free.stability_margin < 2500
    assert held.stability_margin > 1.2 * free.stability_margin and held.error > free.error
    assert held.status == control.ControlStatus.BEST_REACHABLE
    assert held.active_constraint == control.ActiveConstraint.STABILITY and "stability" in held.status_text


# --- coarse to fine ---------------------------------------------------------------------------
def _s_curve_objective(scene):
    centre = scene.centerline_target()
    centre.set_curve(pliant.scenes.s_curve(centre))
    return scene.objective(centre)


def test_interpolation_on_a_mesh_is_exact_for_affine_fields_and_names_bad_input():
    from pliant.mesh import interpolate_on_mesh, make_bar

    coarse, fine = make_bar(3), make_bar(5)
    A = np.array([[1.1, 0.2, -0.1], [0.05, 0.9, 0.3], [0.0, -0.2, 1.2]])
    b = np.array([0.01, -0.02, 0.3])
    values = coarse.rest_positions @ A.T + b
    out = interpolate_on_mesh(coarse, values, fine.rest_positions)
    np.testing.assert_allclose(out, fine.rest_positions @ A.T + b, atol=1e-14)
    outside = np.array([[0.2, 0.0, 0.0], [0.0, 0.05, 0.0]])  # beyond an end, beside the bar
    np.testing.assert_allclose(interpolate_on_mesh(coarse, values, outside), outside @ A.T + b, atol=1e-14)
    scalar = interpolate_on_mesh(coarse, coarse.rest_positions[:, 0], fine.rest_positions)
    np.testing.assert_allclose(scalar, fine.rest_positions[:, 0], atol=1e-14)
    with pytest.raises(ValueError, match="values for a mesh of"):
        interpolate_on_mesh(coarse, values[:-1], fine.rest_positions)
    with pytest.raises(ValueError, match="points must be"):
        interpolate_on_mesh(coarse, values, fine.rest_positions[:, :2])
    bad = values.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        interpolate_on_mesh(coarse, bad, fine.rest_positions)


def test_solve_from_a_coarse_meshs_equilibrium_finds_the_fine_one():
    from pliant.mesh import interpolate_on_mesh, make_bar

    coarse = pliant.scenes.yumi_bar()
    fine, reference = (pliant.scenes.yumi_bar(mesh=make_bar(4)) for _ in range(2))
    theta = coarse.theta0 + np.radians(np.r_[4, -3, 2, 5, 0, 3, 0, -4, 3, -2, 5, 0, 3, 0])
    assert coarse.solve(theta).converged
    assert reference.core.solve(theta).converged  # by continuation from the rest state
    guess = interpolate_on_mesh(coarse.mesh, coarse.positions, fine.mesh.rest_positions)
    s = fine.core.solve_from_guess(theta, guess)
    assert s.converged and s.iterations <= 8, s
    np.testing.assert_array_equal(fine.theta, theta)
    assert np.abs(fine.positions - reference.positions).max() < 1e-6  # the same equilibrium
    # bad input is named and leaves the solved state as it was
    x = fine.positions.copy()
    with pytest.raises(ValueError, match="x_guess contains NaN"):
        fine.core.solve_from_guess(theta, np.full_like(guess, np.nan))
    with pytest.raises(ValueError, match="size of x_guess"):
        fine.core.solve_from_guess(theta, guess[:-1])
    mirrored = guess.copy()
    mirrored[:, 2] *= -1.0  # every element turned inside out
    with pytest.raises(ValueError, match="solve_from_guess"):
        fine.core.solve_from_guess(theta, mirrored)
    np.testing.assert_array_equal(fine.positions, x)


def test_coarse_to_fine_reaches_the_fine_optimum_in_a_few_fine_iterations():
    from pliant.mesh import make_bar

    direct_scene, fine = (pliant.scenes.yumi_bar(mesh=make_bar(4)) for _ in range(2))
    direct = control.minimize(direct_scene, _s_curve_objective(direct_scene), direct_scene.theta0)
    r = control.minimize_coarse_to_fine(fine, pliant.scenes.yumi_bar(), _s_curve_objective)
    assert r.fine_start == "interpolated"
    assert r.status == control.OptimizerStatus.CONVERGED and r.coarse.status == control.OptimizerStatus.CONVERGED
    assert r.mean_error <= 1.01 * direct.mean_error, (r.mean_error, direct.mean_error)
    assert r.fine.iterations <= 6 and direct.iterations >= 15, (r.fine.iterations, direct.iterations)
    np.testing.assert_array_equal(fine.theta, r.theta)
    assert r.cpu_time > 0 and r.wall_time > 0


def test_bench_timing_leaves_the_preparation_out_of_every_clock():
    # wall, process CPU and thread CPU all cover the call alone, not the solve that puts the scene
    # back at its start (here a 0.4 s CPU burn; the call burns 0.02 s)
    from pliant.bench_control import timed

    def burn(seconds):  # of this thread's CPU time
        end = time.thread_time() + seconds
        while time.thread_time() < end:
            pass

    seen, prepared = [], []

    def prepare():
        w0 = time.perf_counter()
        burn(0.4)
        prepared.append(time.perf_counter() - w0)
        return "ready"

    r, wall, cpu, own = timed(lambda ready: seen.append(ready) or burn(0.02) or "result", 2, prepare)
    assert seen == ["ready", "ready"] and r == "result"
    assert 0.02 <= own < 0.2 and 0.019 <= cpu < 0.2, (cpu, own)  # (the two clocks differ by microseconds)
    # the call's own: a twentieth of the preparation's CPU, so under any load less than its wall
    assert 0.02 <= wall < min(prepared), (wall, prepared)


def test_bench_control_rows_give_cpu_time_factorizations_and_the_physical_limit():
    from pliant.bench_control import COLUMNS, _row, fig5_case, fig5_start, physical_limit_ms, timed

    bar = pliant.scenes.yumi_bar()
    r, wall, cpu, own = timed(lambda start: fig5_case(bar, "gauss_newton", max_iterations=3, start=start)[0], 2,
                              lambda: fig5_start(bar))
    limit = physical_limit_ms(bar)
    row = _row("fig5", "gauss_newton", r, wall, cpu, limit, thread_cpu=own)
    assert 0 < row["thread_cpu_ms"] <= row["cpu_ms"] + 1.0  # the optimizer's thread is part of the process
    assert r.iterations == 3 and r.factorizations >= 3  # at least the one at each accepted state
    assert row["factorizations_per_iteration"] == r.factorizations / 3
    assert limit > 0 and row["cpu_ms"] > 0 and row["over_limit"] == pytest.approx(row["cpu_ms_per_iteration"] / limit)
    shown = {key for key, _, _ in COLUMNS}
    assert {"cpu_ms", "thread_cpu_ms", "factorizations_per_iteration", "cpu_ms_per_iteration", "limit_ms",
            "over_limit"} <= shown
