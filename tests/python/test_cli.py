"""The ``pliant`` command as a user runs it."""

import subprocess
import sys

import numpy as np
import pytest

import pliant


def run(*args):
    return subprocess.run([sys.executable, "-m", "pliant.cli", *args], capture_output=True, text=True, timeout=300)


def test_demo_bends_the_bar_and_plots(tmp_path):
    plot = tmp_path / "conv.png"
    out = tmp_path / "demo.npz"
    r = run("demo", "--plot", str(plot), "--export", str(out))
    assert r.returncode == 0, r.stderr
    for word in ("448 nodes", "1458 tetrahedra", "CONVERGED", "mean error", "joint angles (deg)", "time", "j7="):
        assert word in r.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = pliant.load_state(out)
    final_mm = float(r.stdout.split("mean error")[1].split("->")[1].split("mm")[0])
    err = np.linalg.norm(data["centerline_centers"] - data["centerline_targets"], axis=1).mean() * 1e3
    assert err == pytest.approx(final_mm, abs=2e-3)
    assert data["theta"].shape == (14,)


def test_statics_demo_prints_the_summary():
    r = run("demo", "--statics")
    assert r.returncode == 0, r.stderr
    for word in ("448 nodes", "1458 tetrahedra", "CONVERGED", "Newton iterations", "residual", "max sag", "time"):
        assert word in r.stdout


@pytest.mark.parametrize("suffix", [".npz", ".vtu"])
def test_statics_demo_export(tmp_path, suffix):
    path = tmp_path / f"demo{suffix}"
    r = run("demo", "--statics", "--export", str(path))
    assert r.returncode == 0, r.stderr
    assert path.is_file()
    if suffix == ".npz":
        data = pliant.load_state(path)
        sag_mm = float(r.stdout.split("max sag")[1].split()[0])
        sag = np.max(data["rest_positions"][:, 2] - data["positions"][:, 2])
        assert sag * 1e3 == pytest.approx(sag_mm, abs=1e-3)
    else:
        assert pliant.io.read_tet_mesh(path).tets.shape == (1458, 4)


def test_user_mistakes_exit_2_without_traceback(tmp_path):
    r = run("demo", "--export", str(tmp_path / "x.txt"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and ".npz or .vtu" in r.stderr
    r = run("demo", "--mesh", str(tmp_path / "nothere.msh"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "nothere.msh" in r.stderr
    bad = tmp_path / "bad.msh"
    bad.write_text("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 2 1 2\n")
    r = run("demo", "--mesh", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "bad.msh" in r.stderr
    r = run("demo", "--method", "newton")
    assert r.returncode == 2 and "unknown --method" in r.stderr
    r = run("nonsense")
    assert r.returncode == 2


def test_help_everywhere():
    for args in ([], ["demo"], ["bench"], ["mesh"], ["pose"], ["stream"], ["sweep"]):
        r = run(*args, "--help")
        assert r.returncode == 0 and "usage" in r.stdout


def test_bench_quick_runs_and_writes_csv(tmp_path):
    csv = tmp_path / "bench.csv"
    r = run("bench", "statics", "--quick", "--repeats", "1", "--csv", str(csv))
    assert r.returncode == 0, r.stderr
    lines = csv.read_text().strip().splitlines()
    assert lines[0].startswith("suite,case,tets,dofs,cold_ms")
    assert len(lines) == 3  # header + the two quick cases


def test_mesh_regenerates_identical_files(tmp_path):
    r = run("mesh", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(written) >= 6  # the bars, the frame and the example objects
    for p in written:
        assert p.read_bytes() == (pliant.data.meshes_dir() / p.relative_to(tmp_path)).read_bytes()
