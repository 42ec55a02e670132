"""Calibration: the parameter sensitivity through the binding, fits on synthetic truth (with and
without noise, bar and frame), the identifiability warning, the observation file and its errors,
and the fitted scene file loading back."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from pliant import calibrate as cal
from pliant import scenes
from pliant.data import meshes_dir
from pliant.scene_file import SceneFileError
from pliant.statics import StaticsOptions

EXAMPLE = meshes_dir() / "observations" / "bar_three_poses.csv"


@pytest.fixture(scope="module")
def bar():
    return scenes.yumi_bar()


@pytest.fixture(scope="module")
def frame():
    return scenes.yumi_frame()


def hidden(scene, density=None):
    """The "real" object: E 42 kPa, nu 0.36, the left grip 2 mm off in y and -1 mm in z."""
    truth = cal.example_truth(scene)
    if density is not None:
        truth.material.density = density
    return truth


def markers_and_poses(scene):
    return cal.surface_markers(scene.mesh, 20, seed=1), cal.example_poses(scene)


def test_parameter_sensitivity_matches_central_differences_through_the_binding():
    # a relative step of 1e-5 in rho changes the weight by 1e-5: statics must resolve far less
    options = StaticsOptions()
    options.relative_tolerance = 1e-9
    scene = scenes.yumi_bar(statics=options)
    theta = cal.example_poses(scene)[2]
    assert scene.solve(theta).converged
    S = scene.core.parameter_sensitivity()
    F = scene.core.finite_difference_parameter_sensitivity(1e-5)
    names = scene.core.parameter_names()
    assert S.shape == (3 * scene.mesh.num_nodes, 10) and len(names) == 10
    for k, name in enumerate(names):
        assert np.linalg.norm(F[:, k]) > 0, name
        assert np.linalg.norm(S[:, k] - F[:, k]) < 1e-5 * np.linalg.norm(F[:, k]), name


@pytest.mark.parametrize("which", ["bar", "frame"])
def test_noise_free_fit_recovers_the_hidden_parameters(which, bar, frame):
    scene = bar if which == "bar" else frame
    markers, poses = markers_and_poses(scene)
    truth = hidden(scene)
    obs = cal.synthetic_observations(scene, poses, markers, truth)
    before = scene.core.parameters.to_vector()
    with warnings.catch_warnings():
        warnings.simplefilter("error", cal.CalibrationWarning)  # all identifiable: no warning
        r = cal.calibrate(scene, obs, fit="E,nu,grip_offset_left")
    assert r.converged
    assert abs(r.values["youngs_modulus"] / 42e3 - 1) < 0.005
    assert abs(r.values["poisson_ratio"] - 0.36) < 1e-4
    offset = [r.values[f"grip_offset_left_{a}"] for a in "xyz"]
    assert np.allclose(offset, [0.0, 0.002, -0.001], atol=1e-6)
    assert r.rms_mm < 1e-3 and len(r.residuals_mm) == 60
    assert np.array_equal(scene.core.parameters.to_vector(), before)  # the scene is left as it was


def test_e_and_rho_together_warn_yet_noise_free_data_recover_e(bar):
    markers, poses = markers_and_poses(bar)
    obs = cal.synthetic_observations(bar, poses, markers, hidden(bar, density=46.0))
    with pytest.warns(cal.CalibrationWarning, match="youngs_modulus, density"):
        r = cal.calibrate(bar, obs, fit="E,nu,rho,grip_offset_left")
    assert r.unidentifiable == ["youngs_modulus", "density"]
    assert abs(r.values["youngs_modulus"] / 42e3 - 1) < 0.005
    assert abs(r.values["density"] / 46.0 - 1) < 0.005


def test_e_and_rho_from_one_pose_are_named_not_identifiable(bar):
    markers, poses = markers_and_poses(bar)
    obs = cal.synthetic_observations(bar, poses[:1], markers, hidden(bar, density=46.0), noise=1e-3)
    with pytest.warns(cal.CalibrationWarning, match="youngs_modulus, density"):
        r = cal.calibrate(bar, obs, fit="E,rho", max_iterations=3)
    assert r.unidentifiable == ["youngs_modulus", "density"]


@pytest.mark.parametrize("which", ["bar", "frame"])
def test_with_1mm_noise_the_truth_is_within_two_reported_sigma(which, bar, frame):
    scene = bar if which == "bar" else frame
    markers, poses = markers_and_poses(scene)
    obs = cal.synthetic_observations(scene, poses, markers, hidden(scene), noise=1e-3, seed=0)
    r = cal.calibrate(scene, obs, fit="E,nu,grip_offset_left")
    assert r.converged and not r.unidentifiable
    truth = {"youngs_modulus": 42e3, "poisson_ratio": 0.36, "grip_offset_left_x": 0.0,
             "grip_offset_left_y": 0.002, "grip_offset_left_z": -0.001}
    for name, value in truth.items():
        assert 0 < r.std[name] and abs(r.values[name] - value) < 2 * r.std[name], (name, r.values[name], r.std[name])
    assert 0.7e-3 < r.sigma < 1.3e-3  # the noise estimated from the residuals


def test_bounds_hold_and_bad_arguments_are_named(bar):
    markers, poses = markers_and_poses(bar)
    softer = bar.core.parameters
    softer.material.youngs_modulus = 42e3
    obs = cal.synthetic_observations(bar, poses[:1], markers, softer)
    r = cal.calibrate(bar, obs, fit="E", bounds={"youngs_modulus": (45e3, 60e3)})
    assert r.values["youngs_modulus"] == pytest.approx(45e3)  # the truth (42 kPa) is below the bound
    with pytest.raises(ValueError, match="unknown parameter 'stiffnes'"):
        cal.calibrate(bar, obs, fit="E,stiffnes")
    with pytest.raises(ValueError, match="named twice"):
        cal.calibrate(bar, obs, fit="E,youngs_modulus")
    with pytest.raises(ValueError, match="not fitted"):
        cal.calibrate(bar, obs, fit="E", initial={"nu": 0.3})
    with pytest.raises(ValueError, match="low < high"):
        cal.calibrate(bar, obs, fit="E", bounds={"youngs_modulus": (5e4, 1e4)})
    bad = cal.Observations([cal.PoseObservations("p", poses[0], ["m"], [markers[0]], np.array([[np.nan, 0, 0]]))])
    with pytest.raises(ValueError, match="NaN or infinite"):
        cal.calibrate(bar, bad, fit="E")


def test_nearest_surface_point_lies_on_the_surface(bar):
    X = bar.mesh.rest_positions
    top = X[:, 2].max()
    centre = X.mean(axis=0)
    b = cal.surface_binding(bar.mesh, centre + [0.003, 0.001, 0.05])  # 5 cm above the top face
    p = b.position(X)
    assert p[2] == pytest.approx(top, abs=1e-9)
    assert np.allclose(p[:2], (centre + [0.003, 0.001, 0])[:2], atol=1e-9)
    assert b.weights.sum() == pytest.approx(1.0) and np.all(b.weights >= 0)


def test_observations_round_trip_through_the_csv(tmp_path, bar):
    markers, poses = markers_and_poses(bar)
    obs = cal.synthetic_observations(bar, poses, markers, noise=1e-3)
    path = tmp_path / "obs.csv"
    cal.write_observations(path, obs, bar, comment="two lines\nof comment")
    back = cal.read_observations(path, bar)
    assert [p.name for p in back.poses] == [p.name for p in obs.poses]
    for a, b in zip(obs.poses, back.poses):
        assert np.allclose(a.theta, b.theta, rtol=0, atol=1e-15)
        assert np.allclose(a.measured, b.measured, rtol=0, atol=1e-9)
        for ma, mb in zip(a.bindings, b.bindings):
            assert np.allclose(ma.position(bar.positions), mb.position(bar.positions), atol=1e-11)


def test_the_shipped_example_is_what_its_generator_makes(tmp_path):
    made = tmp_path / "example.csv"
    cal.write_example_observations(made)
    shipped = [line.split(",") for line in EXAMPLE.read_text().splitlines() if not line.startswith("#")]
    fresh = [line.split(",") for line in made.read_text().splitlines() if not line.startswith("#")]
    assert len(shipped) == len(fresh) == 61 and shipped[0] == fresh[0]
    for a, b in zip(shipped[1:], fresh[1:]):
        assert a[:2] == b[:2] and a[5] == b[5]  # pose, marker, tet
        assert np.allclose(np.array(a[2:5], float), np.array(b[2:5], float), atol=1e-8)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "pliant.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_cli_fits_the_example_and_writes_a_scene_file_that_loads(tmp_path, bar):
    out = tmp_path / "fitted.yaml"
    p = run_cli("calibrate", EXAMPLE, "--scene", "bar", "--fit", "E,nu,grip_offset_left", "--out", out, "--residuals")
    assert p.returncode == 0, p.stderr
    assert "youngs_modulus" in p.stdout and "line    64" in p.stdout  # the residual of the file's last line
    fitted = scenes.load_scene(out)
    params = fitted.core.parameters
    E = params.material.youngs_modulus
    # the file's comment says E = value +- std; the truth (42 kPa) lies within 2 std
    std = float(out.read_text().split("youngs_modulus = ")[1].split("+-")[1].split()[0])
    assert abs(E - 42e3) < 2 * std
    assert np.abs(fitted.mesh.rest_positions - bar.mesh.rest_positions).max() < 1e-12
    assert np.array_equal(np.sort(fitted.core.grip_nodes), np.sort(bar.core.grip_nodes))
    assert params.grip_stiffness == pytest.approx(bar.core.grip_stiffness, rel=1e-15)
    # the loaded scene is the default bar with the fitted parameters
    twin = scenes.yumi_bar()
    assert twin.set_parameters(params).converged
    assert np.abs(twin.positions - fitted.positions).max() < 1e-9
    # and a sequence runs on it
    seq = tmp_path / "seq.yaml"
    seq.write_text(f"scene: {out.name}\nduration: 0.2\nsteps:\n  - at: 0.0\n    note: hold\n")
    from pliant.sequence import load_sequence

    assert load_sequence(seq).scene == {"scene_file": str(out)}


def test_cli_refuses_bad_input_with_exit_2(tmp_path):
    p = run_cli("calibrate", tmp_path / "missing.csv")
    assert p.returncode == 2 and "no such observation file" in p.stderr
    p = run_cli("calibrate", EXAMPLE, "--fit", "E,young")
    assert p.returncode == 2 and "unknown parameter 'young'" in p.stderr
    p = run_cli("calibrate", EXAMPLE, "--initial", "E=abc")
    assert p.returncode == 2 and "NAME=VALUE" in p.stderr
    p = run_cli("calibrate", EXAMPLE, "--scene", "plate")
    assert p.returncode == 2 and "--scene must be bar, frame" in p.stderr


def example_rows():
    lines = EXAMPLE.read_text().splitlines()
    return [ln for ln in lines if not ln.startswith("#")]


def with_row(tmp_path, header_edit=None, row_edit=None, extra_rows=()):
    """The example's header and first two rows, edited; the file's path. Line 1 is the header."""
    rows = example_rows()
    header, first, second = rows[0], rows[1], rows[2]
    if header_edit:
        header = header_edit(header)
    if row_edit:
        second = row_edit(second)
    path = tmp_path / "obs.csv"
    path.write_text("\n".join([header, first, second, *extra_rows]) + "\n")
    return path


def set_field(row: str, index: int, value: str) -> str:
    cells = row.split(",")
    cells[index] = value
    return ",".join(cells)


@pytest.mark.parametrize("edit, message", [
    (lambda r: set_field(r, 2, "abc"), ":3: column 'x': expected a number, got 'abc'"),
    (lambda r: set_field(r, 3, "nan"), ":3: column 'y': is nan: observations must be finite"),
    (lambda r: set_field(r, 4, "inf"), ":3: column 'z': is inf: observations must be finite"),
    (lambda r: set_field(r, 4, ""), ":3: column 'z': is empty; expected a number"),
    (lambda r: r + ",1", ":3: 25 fields, the header (line 1) has 24"),
    (lambda r: set_field(r, 5, "99999"), ":3: column 'tet': element 99999 is outside"),
    (lambda r: set_field(r, 5, "1.5"), ":3: column 'tet': expected an element index, got '1.5'"),
    (lambda r: set_field(r, 6, "0.9"), ":3: column 'b0': barycentric coordinates must be >= 0 and sum to 1"),
    (lambda r: set_field(r, 0, ""), ":3: column 'pose': is empty"),
    (lambda r: set_field(r, 10, "-0.5"), "the joints of a pose are the same on all its rows"),
    (lambda r: set_field(r, 10, "9"), ":3: column 'yumi_joint_1_l': 9 rad is outside the joint's limits"),
    (lambda r: set_field(r, 1, "m00"), ":3: column 'marker': marker 'm00' is placed differently on line 2"),
    (lambda r: ",".join(r.split(",")[:5] + [""] * 5 + r.split(",")[10:]),
     ":3: give the marker's place either by tet, b0..b3 or by rest_x, rest_y, rest_z (neither given)"),
])
def test_a_malformed_row_is_named_by_line_and_column(tmp_path, bar, edit, message):
    path = with_row(tmp_path, row_edit=edit)
    with pytest.raises(cal.ObservationFileError) as e:
        cal.read_observations(path, bar)
    assert message in str(e.value) and str(path) in str(e.value)


@pytest.mark.parametrize("edit, message", [
    (lambda h: h.replace(",x,", ",xx,"), ":1: unknown column(s) 'xx'"),
    (lambda h: h.replace(",yumi_joint_6_r", ""), ":1: missing column(s) 'yumi_joint_6_r'"),
    (lambda h: h.replace(",marker,", ",pose,"), ":1: column(s) 'pose' appear more than once"),
    (lambda h: h.replace("tet,b0,b1,b2,b3", "tet,b0,b1,b2,rest_x"), ":1: columns tet, b0, b1, b2, b3 go together"),
])
def test_a_malformed_header_is_named(tmp_path, bar, edit, message):
    path = with_row(tmp_path, header_edit=edit)
    with pytest.raises(cal.ObservationFileError) as e:
        cal.read_observations(path, bar)
    assert message in str(e.value)


def test_empty_and_headless_files_and_both_placements(tmp_path, bar):
    empty = tmp_path / "empty.csv"
    empty.write_text("# nothing\n")
    with pytest.raises(cal.ObservationFileError, match="empty observation file"):
        cal.read_observations(empty, bar)
    header_only = tmp_path / "header.csv"
    header_only.write_text(example_rows()[0] + "\n")
    with pytest.raises(cal.ObservationFileError, match=":1: no observations after the header"):
        cal.read_observations(header_only, bar)
    # a rest-position marker: both placements on one row is refused, one alone is read
    rows = example_rows()
    header = rows[0].replace("b3,", "b3,rest_x,rest_y,rest_z,")
    r = rows[1].split(",")
    both = ",".join(r[:10] + ["0.45", "0.0", "0.4"] + r[10:])
    rest_only = ",".join(r[:5] + [""] * 5 + ["0.45", "0.0", "0.4"] + r[10:])
    path = tmp_path / "rest.csv"
    path.write_text(f"{header}\n{rest_only}\n{both}\n")
    with pytest.raises(cal.ObservationFileError, match=":3: give the marker's place either .* \\(both given\\)"):
        cal.read_observations(path, bar)
    path.write_text(f"{header}\n{rest_only}\n")
    obs = cal.read_observations(path, bar)
    assert obs.poses[0].bindings[0].position(bar.mesh.rest_positions)[2] == pytest.approx(
        bar.mesh.rest_positions[:, 2].max())


def test_scene_file_offsets_are_read_and_checked(tmp_path):
    good = tmp_path / "fitted.yaml"
    assert run_cli("calibrate", EXAMPLE, "--fit", "E", "--out", good).returncode == 0
    text = good.read_text()
    bad = tmp_path / "bad.yaml"
    last = text.rindex("offset: [0.0, 0.0, 0.0]")  # the right grip's
    bad.write_text(text[:last] + "offset: [0.0, 0.0]" + text[last + len("offset: [0.0, 0.0, 0.0]"):])
    line = next(k for k, ln in enumerate(bad.read_text().splitlines(), 1) if "offset: [0.0, 0.0]" in ln)
    with pytest.raises(SceneFileError, match=f"bad.yaml:{line}: grip 'right': offset"):
        scenes.load_scene(bad)
    shifted = tmp_path / "shifted.yaml"
    shifted.write_text(text[:last] + "offset: [0.0, 0.0, 0.003]" + text[last + len("offset: [0.0, 0.0, 0.0]"):])
    s = scenes.load_scene(shifted)
    assert np.allclose(s.core.parameters.grip_offsets[1], [0, 0, 0.003])


def test_bench_calibrate_quick_writes_its_table(tmp_path):
    csv = tmp_path / "bench.csv"
    p = run_cli("bench", "calibrate", "--quick", "--csv", csv)
    assert p.returncode == 0, p.stderr
    lines = csv.read_text().strip().splitlines()
    assert lines[0].startswith("suite,case,noise_mm,wall_ms,cpu_ms,iterations")
    assert len(lines) == 5  # two cases, with and without noise
    import csv as csv_module

    rows = list(csv_module.DictReader(lines))
    # without noise every case recovers E (the E-with-rho case through the grips' compliance)
    assert all(abs(float(r["E_err_pct"])) < 0.5 for r in rows if float(r["noise_mm"]) == 0)
    assert [r["unidentifiable"] for r in rows] == ["youngs_modulus density", "-"] * 2
