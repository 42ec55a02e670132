"""Tetrahedral meshes from a user's closed surface (pliant.tetrahedralize, pliant mesh
tetrahedralize): the volume kept, positive well-shaped tets pliant can solve, and surfaces that
cannot bound a solid refused with what is wrong."""

import subprocess
import sys

import numpy as np
import pytest

import pliant
from pliant.tetrahedralize import MeshQuality, check_closed_surface, parse_size, tetrahedralize


def write_stl(path, V, F):
    """ASCII STL: every triangle repeats its vertices, as CAD exports do."""
    lines = ["solid s"]
    for a, b, c in F:
        n = np.cross(V[b] - V[a], V[c] - V[a])
        n = n / np.linalg.norm(n)
        lines += [f"facet normal {n[0]} {n[1]} {n[2]}", " outer loop"]
        lines += [f"  vertex {V[k][0]:.12g} {V[k][1]:.12g} {V[k][2]:.12g}" for k in (a, b, c)]
        lines += [" endloop", "endfacet"]
    path.write_text("\n".join(lines + ["endsolid s", ""]))
    return path


def box_surface(size=(0.1, 0.03, 0.02)):
    V = np.array([[x, y, z] for x in (0, size[0]) for y in (0, size[1]) for z in (0, size[2])], dtype=float)
    F = np.array([[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
                  [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    return V, F


def sphere_surface(radius=0.03, levels=4):
    """An octahedron subdivided `levels` times and pushed onto the sphere."""
    V = [np.array(v, dtype=float) for v in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1])]
    F = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    for _ in range(levels):
        mids, finer = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in mids:
                V.append((V[a] + V[b]) / 2)
                mids[key] = len(V) - 1
            return mids[key]

        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            finer += [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
        F = finer
    V = np.array(V)
    return radius * V / np.linalg.norm(V, axis=1, keepdims=True), np.array(F)


def test_a_closed_box_keeps_its_volume_and_gets_positive_well_shaped_tets(tmp_path):
    path = write_stl(tmp_path / "box.stl", *box_surface())
    mesh, q = tetrahedralize(path, "5mm")
    assert isinstance(q, MeshQuality) and q.num_tets == mesh.num_tets > 500
    assert q.enclosed_volume == pytest.approx(0.1 * 0.03 * 0.02, rel=1e-6)  # surface files load in single precision
    assert q.volume_error < 1e-9  # flat faces: the remeshed box is the box
    assert np.all(mesh.rest_volumes > 0) and mesh.total_volume == pytest.approx(q.volume, rel=1e-12)
    assert q.min_dihedral_deg > 10.0
    assert np.allclose(mesh.bbox_min, [0, 0, 0], atol=1e-9) and np.allclose(mesh.bbox_max, [0.1, 0.03, 0.02], atol=1e-9)
    # pliant can solve it: held at one end, it sags under gravity
    body = pliant.ElasticBody(mesh)
    body.anchor(body.nodes_where(lambda X: X[:, 0] <= 1e-9))
    assert body.solve().converged
    assert 0 < body.max_sag() < 0.05


def test_a_curved_surface_keeps_its_volume_within_one_percent(tmp_path):
    path = write_stl(tmp_path / "ball.stl", *sphere_surface())
    mesh, q = tetrahedralize(path, 0.004)
    assert q.volume_error < 0.01, q
    assert q.min_dihedral_deg > 10.0
    assert np.linalg.norm(mesh.rest_positions, axis=1).max() == pytest.approx(0.03, rel=1e-6)
    # keeping the surface's own triangles keeps exactly its volume
    kept, qk = tetrahedralize(path, 0.004, remesh_surface=False)
    assert qk.volume_error < 1e-9 and qk.num_tets > 0


def test_surfaces_that_cannot_bound_a_solid_are_refused_by_name(tmp_path):
    V, F = box_surface()
    with pytest.raises(ValueError, match=r"'.*open.stl' is not closed: 3 edge\(s\) belong to one triangle only"):
        tetrahedralize(write_stl(tmp_path / "open.stl", V, F[:-1]), "5mm")
    flipped = F.copy()
    flipped[0] = flipped[0][[0, 2, 1]]
    with pytest.raises(ValueError, match="not consistently oriented"):
        check_closed_surface(V, flipped)
    twice = np.vstack([F, F[:2]])
    with pytest.raises(ValueError, match="not a manifold|zero area|oriented"):
        check_closed_surface(V, twice)
    degenerate = np.vstack([F, [[0, 1, 1]]])
    with pytest.raises(ValueError, match="zero area"):
        check_closed_surface(V, degenerate)
    with pytest.raises(ValueError, match="at least 4"):
        check_closed_surface(V, F[:3])
    # inward-facing triangles bound the same solid
    _, q = tetrahedralize(write_stl(tmp_path / "inward.stl", V, F[:, [0, 2, 1]]), "1cm")
    assert q.volume_error < 1e-9


def test_sizes_are_lengths():
    assert parse_size("5mm") == pytest.approx(0.005)
    assert parse_size(" 0.5 cm") == pytest.approx(0.005)
    assert parse_size("0.005") == 0.005 and parse_size(0.01) == 0.01
    for bad in ("-1", "0", "5 inches", "nan", "inf", ""):
        with pytest.raises(ValueError, match="size"):
            parse_size(bad)


def test_the_cli_writes_the_mesh_and_reports_its_quality(tmp_path):
    surface = write_stl(tmp_path / "box.stl", *box_surface())
    out = tmp_path / "box.msh"
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "mesh", "tetrahedralize", str(surface), "--size", "1cm",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "tets" in r.stdout and "smallest dihedral angle" in r.stdout and "0.00 % off" in r.stdout
    assert pliant.load_mesh(out).num_tets > 0
    open_surface = write_stl(tmp_path / "open.stl", *(lambda V, F: (V, F[:-1]))(*box_surface()))
    for args, words in ((["--size", "1cm", str(open_surface)], "not closed"),
                        (["--size=-3mm", str(surface)], "positive length"),
                        (["--size", "1e-6", str(surface)], "choose a larger size"),
                        (["--size", "1cm", str(tmp_path / "missing.stl")], "no such surface"),
                        (["--size", "1cm", "--out", str(tmp_path / "x.txt"), str(surface)], ".msh, .vtu or .mesh")):
        r = subprocess.run([sys.executable, "-m", "pliant.cli", "mesh", "tetrahedralize", *args],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert "Traceback" not in r.stderr and words in r.stderr, (args, r.stderr)
