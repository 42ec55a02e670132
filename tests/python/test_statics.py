"""Statics through the bindings, checked against an independent numpy implementation."""

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

import pliant


def numpy_forces(data):
    """Net nodal forces of an exported state, computed from its documented keys only."""
    X, x, T = data["rest_positions"], data["positions"], data["tets"]
    E, nu, rho, g = data["youngs_modulus"], data["poisson_ratio"], data["density"], data["gravity"]
    mu = E / (2 * (1 + nu))
    lam = E * nu / ((1 + nu) * (1 - 2 * nu))
    Dm = np.stack([X[T[:, k]] - X[T[:, 0]] for k in (1, 2, 3)], axis=2)  # (m, 3, 3) columns
    Ds = np.stack([x[T[:, k]] - x[T[:, 0]] for k in (1, 2, 3)], axis=2)
    vol = np.linalg.det(Dm) / 6
    Dm_inv = np.linalg.inv(Dm)
    F = Ds @ Dm_inv
    J = np.linalg.det(F)
    FinvT = np.transpose(np.linalg.inv(F), (0, 2, 1))
    P = mu * (F - FinvT) + lam * np.log(J)[:, None, None] * FinvT
    # force on corners 1..3 is -V P Dm^-T, corner 0 balances them
    H = -vol[:, None, None] * P @ np.transpose(Dm_inv, (0, 2, 1))
    f = np.zeros_like(x)
    for k in range(3):
        np.add.at(f, T[:, k + 1], H[:, :, k])
        np.add.at(f, T[:, 0], -H[:, :, k])
    masses = np.zeros(len(X))
    for k in range(4):
        np.add.at(masses, T[:, k], rho * vol / 4)
    f += masses[:, None] * g
    K = np.broadcast_to(data["anchor_stiffness"], data["anchor_nodes"].shape)
    np.add.at(f, data["anchor_nodes"], -K[:, None] * (x[data["anchor_nodes"]] - data["anchor_targets"]))
    return f


def test_solved_bar_is_in_equilibrium_by_exported_data(held_bar, tmp_path):
    s = held_bar.solve()
    assert s.converged, s.brief_report()
    path = tmp_path / "state.npz"
    held_bar.export(path)
    data = pliant.load_state(path)
    for key, shape in [("rest_positions", (448, 3)), ("positions", (448, 3)), ("tets", (1458, 4)),
                       ("gravity", (3,)), ("anchor_targets", (64, 3)), ("anchor_nodes", (64,))]:
        assert data[key].shape == shape, key
    assert data["status"] == "CONVERGED"
    f = numpy_forces(data)
    weight = data["density"] * held_bar.mesh.total_volume * 9.81
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-6 * weight
    # and it matches the solver's own residual
    assert np.max(np.linalg.norm(f, axis=1)) == pytest.approx(s.residual, abs=1e-9 * weight)
    # the elastic force is not trivially zero: the sag is real
    assert 1.0e-3 < held_bar.max_sag() < 3.0e-3


def test_gradient_and_hessian_match_finite_differences(bar_mesh):
    small = pliant.make_box([0.04, 0.02, 0.02], [2, 1, 1])
    body = pliant.ElasticBody(small)
    rng = np.random.default_rng(0)
    x = small.rest_positions + 1e-3 * rng.uniform(-1, 1, size=small.rest_positions.shape)
    g = body.problem.gradient(x)
    H = body.problem.hessian(x).toarray()
    h = 1e-7
    for i in rng.choice(x.size, 8, replace=False):
        e = np.zeros(x.size)
        e[i] = h
        e = e.reshape(-1, 3)
        fd = (body.problem.value(x + e) - body.problem.value(x - e)) / (2 * h)
        assert fd == pytest.approx(g.reshape(-1)[i], rel=1e-6, abs=1e-9)
        fdH = (body.problem.gradient(x + e) - body.problem.gradient(x - e)).reshape(-1) / (2 * h)
        np.testing.assert_allclose(H[:, i], fdH, rtol=1e-5, atol=1e-6 * np.abs(H).max())


def test_warm_resolve_and_anchor_moves(held_bar):
    assert held_bar.solve().converged
    term = held_bar.anchors[0]
    t = np.array(term.targets)
    t[t[:, 0] > 0, 2] += 0.002
    term.set_targets(t)
    s = held_bar.solve()
    assert s.converged and s.iterations <= 3
    with pytest.raises(ValueError, match="not finite"):
        term.set_targets(np.full_like(t, np.nan))


def test_bad_start_is_a_status_and_keeps_the_solution(held_bar):
    assert held_bar.solve().converged
    before = held_bar.positions.copy()
    bad = before.copy()
    bad[held_bar.mesh.tets[0, 0]] += 0.05
    s = held_bar.solve(start=bad)
    assert s.status == pliant.StaticsStatus.INVALID_START
    assert "inverted" in s.message
    np.testing.assert_array_equal(held_bar.positions, before)
    nan = before.copy()
    nan[0, 0] = np.nan
    assert held_bar.solve(start=nan).status == pliant.StaticsStatus.INVALID_START


def test_unheld_body_fails_cleanly():
    body = pliant.ElasticBody(pliant.make_box([0.1, 0.02, 0.02], [4, 1, 1]))
    opt = pliant.StaticsOptions()
    opt.max_iterations = 5
    body.solver.options = opt
    s = body.solve()
    assert not s.converged
    assert np.all(np.isfinite(body.positions))


def test_input_errors_are_value_and_index_errors(bar_mesh):
    with pytest.raises(ValueError, match="poisson_ratio"):
        pliant.Material(poisson_ratio=0.5)
    with pytest.raises(ValueError, match="gravity"):
        pliant.ElasticBody(bar_mesh, gravity=(0, 0))
    body = pliant.ElasticBody(bar_mesh)
    with pytest.raises(IndexError, match="outside"):
        body.anchor([0, 10_000])
    with pytest.raises(ValueError, match="stiffness"):
        body.anchor([0], stiffness=-1.0)
    opt = pliant.StaticsOptions()
    opt.linear_solver = "nope"
    with pytest.raises(ValueError, match="unknown linear solver"):
        body.solver.options = opt
    with pytest.raises(ValueError, match="rows"):
        body.solve(start=np.zeros((3, 3)))


def test_solve_releases_the_gil(bar_mesh):
    # two bodies solved in two threads at once finish correctly (the GIL is released in solve)
    bodies = []
    for _ in range(2):
        b = pliant.ElasticBody(bar_mesh)
        b.anchor(b.nodes_where(lambda X: np.abs(X[:, 0]) >= 0.14 - 1e-9))
        bodies.append(b)
    results = [None, None]

    def run(i):
        results[i] = bodies[i].solve()

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60.0)
        assert not t.is_alive(), "a solve hangs"
    assert all(r.converged for r in results)
    np.testing.assert_allclose(bodies[0].positions, bodies[1].positions, atol=1e-12)


def test_vtu_export_reads_back(held_bar, tmp_path):
    held_bar.solve()
    path = tmp_path / "state.vtu"
    held_bar.export(path)
    data = pliant.io.read_tet_mesh(path)
    np.testing.assert_allclose(data.points, held_bar.positions, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(data.tets, held_bar.mesh.tets)
    np.testing.assert_allclose(data.point_data["displacement"], held_bar.displacements, atol=1e-15)
    assert data.cell_data["volume_ratio"].shape == (held_bar.mesh.num_tets,)
    with pytest.raises(ValueError, match="suffix"):
        held_bar.export(tmp_path / "state.txt")


def test_blas_threads_are_one_unless_pliant_blas_threads_says_otherwise():
    # the thread count is chosen when a factorization is analysed: one by default, N for
    # PLIANT_BLAS_THREADS=N, and for "auto" one below 10 Gflop (the default bar has 5 Mflop)
    code = ("from pliant import scenes; import re; "
            "print(re.search(r'BLAS threads (\\d+)', scenes.yumi_bar().core.solver.linear_solver).group(1))")
    for value, expected in ((None, "1"), ("3", "3"), ("auto", "1")):
        env = {k: v for k, v in os.environ.items() if k != "PLIANT_BLAS_THREADS"}
        if value is not None:
            env["PLIANT_BLAS_THREADS"] = value
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == expected, (value, out.stdout)


@pytest.mark.skipif(not pliant._core.with_cholmod, reason="built without CHOLMOD")
def test_cholmods_one_thread_openmp_regions_skip_the_runtime():
    # in the module as Python loads it: CHOLMOD's per-supernode OpenMP regions (one thread each)
    # reach pliant's GOMP_parallel and run directly, without the runtime's team and barrier
    code = ("from pliant import scenes; from pliant._core import fem; b = scenes.yumi_bar(); "
            "n = fem.serial_openmp_regions(); b.solve(b.theta0 + 0.01); "
            "print(fem.serial_openmp_shortcut(), fem.serial_openmp_regions() - n)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    shortcut, regions = out.stdout.split()
    assert shortcut == "True" and int(regions) > 100, out.stdout  # about 320 per factorization
