"""Posing sequences: the YAML format, its checks, and `pliant pose`."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pliant
from pliant import control, sequence

SEQUENCES = Path(pliant.data.meshes_dir()) / "sequences"


def write(tmp_path, text):
    p = tmp_path / "seq.yaml"
    p.write_text(text)
    return p


def test_optimizer_numbers_without_a_dot_are_numbers(tmp_path):
    # YAML 1.1 reads 1e-4 as a string; the optimizer options take it as the number it plainly is
    seq = sequence.load_sequence(write(tmp_path, "optimizer: {initial_damping: 1e-4, method: lbfgs}\n"
                                                 "steps: [{at: 0, note: x}]\n"))
    assert seq.optimizer == {"method": "lbfgs", "initial_damping": 1e-4}
    with pytest.raises(sequence.SequenceError, match="initial_damping"):  # quoted, it is text
        sequence.load_sequence(write(tmp_path, "optimizer: {initial_damping: '1e-4'}\nsteps: [{at: 0, note: x}]\n"))
    with pytest.raises(sequence.SequenceError, match="unknown optimizer 'inf'"):  # only number fields
        sequence.load_sequence(write(tmp_path, "optimizer: {method: inf}\nsteps: [{at: 0, note: x}]\n"))


def test_shipped_sequences_parse():
    names = sorted(p.name for p in SEQUENCES.glob("*.yaml"))
    assert names == ["fig4_frame.yaml", "fig5_s_curve.yaml", "fig7_session.yaml", "plate.yaml", "ring.yaml",
                     "u_part.yaml"]
    for p in SEQUENCES.glob("*.yaml"):
        seq = sequence.load_sequence(p)
        assert seq.steps and seq.duration >= seq.steps[-1].at


@pytest.mark.parametrize("text, line, fragment", [
    ("steps:\n  - at: 0\n    targts: []\n", 3, "unknown key 'targts' in step 1"),
    ("steps:\n  - at: -1\n", 2, "at must be >= 0"),
    ("steps:\n  - at: 1\n  - at: 0.5\n", 3, "time order"),
    ("scene: yumi_rope\nsteps:\n  - at: 0\n", 1, "unknown scene 'yumi_rope'"),
    ("steps:\n  - at: 0\n    targets:\n      - {node: 3, target: [0, 0]}\n", 4, "3 finite numbers"),
    ("steps:\n  - at: 0\n    targets:\n      - {node: 3}\n", 4, "exactly one of 'target' or 'offset'"),
    ("steps:\n  - at: 0\n    targets:\n      - {node: 1.5, target: [0, 0, 0]}\n", 4, "node must be a node index"),
    ("optimizer: {method: newton}\nsteps:\n  - at: 0\n", 1, "unknown optimizer"),
    ("steps: [\n", 2, "malformed YAML"),
    ("duration: 1\nsteps:\n  - at: 5\n", 1, "ends before the last step"),
    ("name: x\n", 1, "missing key 'steps'"),
    ("name: !!python/object/apply:os.system ['true']\nsteps: [{at: 0, note: x}]\n", 1, "unsupported YAML tag"),
    ("steps:\n  - at: !seconds 3\n    note: x\n", 2, "'!seconds'"),
    ("steps: [{at: 0, note: x}]\nduration: 3\nduration: 4\n", 3, "duplicate key 'duration'"),
    ("steps:\n  - at: 0\n    at: 1\n", 3, "duplicate key 'at'"),
    ("stream: sim\nsteps: [{at: 0, note: x}]\n", 1, "pliant pose --stream"),
    ("name: ../escaped\nsteps: [{at: 0, note: x}]\n", 1, "file name"),
    ("name: a/b\nsteps: [{at: 0, note: x}]\n", 1, "file name"),
    ("optimizer: {max_step: -1}\nsteps: [{at: 0, note: x}]\n", 1, "max_step"),
    ("optimizer: {max_iterations: many}\nsteps: [{at: 0, note: x}]\n", 1, "max_iterations"),
    ("a: &a [*a]\nsteps: [{at: 0, note: x}]\n", 1, "recursive"),
])
def test_bad_files_name_the_line_and_key(tmp_path, text, line, fragment):
    with pytest.raises(sequence.SequenceError) as info:
        sequence.load_sequence(write(tmp_path, text))
    msg = str(info.value)
    assert f"seq.yaml:{line}:" in msg and fragment in msg, msg


YUMI_URDF = Path(pliant.data.meshes_dir()) / "yumi" / "yumi.urdf"


def urdf_scene(extra=""):
    ref = ", ".join(repr(float(v)) for v in pliant.robots.YUMI_REFERENCE)
    return (f"scene:\n  urdf: {YUMI_URDF}\n  grasp_links: [gripper_l_grasp, gripper_r_grasp]\n"
            f"  reference: [{ref}]\n{extra}steps:\n  - at: 0\n    centerline: {{s_curve: 0.02}}\nduration: 0.5\n")


def test_a_scene_from_a_urdf_file(tmp_path):
    seq = sequence.load_sequence(write(tmp_path, urdf_scene()))
    scene = sequence.build_scene(seq.scene)
    builtin = pliant.scenes.yumi_bar()  # the same robot, bar and pose given as files
    np.testing.assert_allclose(scene.positions, builtin.positions, atol=1e-9)
    assert scene.robot.collision is None and scene.name == "yumi_bar"  # named after the URDF file
    res = sequence.run_sequence(seq, tmp_path / "out", time_scale=1.0)
    assert (tmp_path / "out" / "joints.csv").is_file() and np.isfinite(res.final_error)
    spheres = YUMI_URDF.parent / "yumi_collision_spheres.txt"
    seq = sequence.load_sequence(write(tmp_path, urdf_scene(f"  collision_spheres: {spheres}\n")))
    assert sequence.build_scene(seq.scene).robot.collision is not None


@pytest.mark.parametrize("edit, line, fragment", [
    (("gripper_r_grasp]", "gripper_r_tool]"), 3, "no link 'gripper_r_tool'"),
    (("  grasp_links: [gripper_l_grasp, gripper_r_grasp]\n", ""), 2, "needs grasp_links"),
    (("  reference: [", "  reference: [0.1, "), 4, "reference must be 14 joint values"),
    (("yumi.urdf", "nope.urdf"), 2, "does not exist"),
    (("  urdf: ", "  bar_msh: "), 2, "unknown key 'bar_msh'"),
])
def test_bad_urdf_scenes_name_the_line(tmp_path, edit, line, fragment):
    text = urdf_scene().replace(*edit)
    with pytest.raises(sequence.SequenceError) as info:
        sequence.load_sequence(write(tmp_path, text))
    msg = str(info.value)
    assert f"seq.yaml:{line}:" in msg and fragment in msg, msg


def test_scene_keys_need_a_urdf(tmp_path):
    with pytest.raises(sequence.SequenceError, match="grasp_links is for a robot given by 'urdf'"):
        sequence.load_sequence(write(tmp_path, "scene: {grasp_links: [a, b]}\nsteps:\n  - at: 0\n"))
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
                   "<child link='b'/></joint><link name='b'/></robot>")
    with pytest.raises(sequence.SequenceError, match="seq.yaml:1:.*limit"):
        sequence.load_sequence(write(tmp_path, f"scene: {{urdf: {bad}, grasp_links: [a, b]}}\nsteps:\n  - at: 0\n"))


def test_run_writes_results_that_agree_with_the_api(tmp_path):
    seq = sequence.load_sequence(SEQUENCES / "fig5_s_curve.yaml")
    res = sequence.run_sequence(seq, tmp_path / "out", time_scale=0.5)
    out = tmp_path / "out"
    for name in ("joints.csv", "error.csv", "final.npz", "final.vtu", "error.png", "joints.png"):
        assert (out / name).is_file(), name
    rows = list(csv.reader(open(out / "joints.csv")))
    assert rows[0][1:] == [f"{n}_rad" for n in res.scene.robot.joint_names]
    last = np.array([float(v) for v in rows[-1][1:]])
    np.testing.assert_allclose(last, res.thetas[-1])
    errors = list(csv.reader(open(out / "error.csv")))
    assert float(errors[-1][1]) == pytest.approx(res.final_error * 1e3, rel=1e-9)
    data = pliant.load_state(out / "final.npz")
    np.testing.assert_allclose(data["theta"], res.scene.theta)
    assert res.final_error < 2e-3  # the S converges to about 0.93 mm
    lo, hi = res.scene.robot.lower_limits, res.scene.robot.upper_limits
    assert np.all(res.thetas >= lo) and np.all(res.thetas <= hi)


def test_run_streams_to_the_simulated_controller(tmp_path):
    seq = sequence.load_sequence(SEQUENCES / "fig5_s_curve.yaml")
    res = sequence.run_sequence(seq, tmp_path / "s", time_scale=1.0, stream="sim")
    rows = list(csv.reader(open(tmp_path / "s" / "streamed.csv")))
    assert rows[0][1] == "yumi_joint_1_l_commanded_rad" and rows[0][15] == "yumi_joint_1_l_measured_rad"
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    assert data.shape[1] == 29 and len(data) > 10
    commanded, measured = data[:, 1:15], data[:, 15:]
    assert np.all(np.isfinite(commanded)) and np.all(np.isfinite(measured))  # the session started first
    # the simulated robot started where the scene was, and ended where the published path ended
    np.testing.assert_allclose(commanded[0], res.thetas[0], atol=1e-9)
    np.testing.assert_allclose(commanded[-1], res.thetas[-1], atol=1e-9)
    assert np.abs(measured[-1] - res.thetas[-1]).max() < 1e-6
    # what the controller received moved within the streamer's (= the path's) speed limits, as the
    # simulated controller judged it over its own 4 ms cycles (the differences of streamed.csv's
    # samples divide by this loop's sampling times, whose jitter is no speed of the arm)
    assert set(res.streamed) == {"left", "right"}
    for arm in res.streamed.values():
        assert arm["max_step_ratio"] <= 1.0 + 1e-6 and arm["step_violations"] == 0 and arm["limit_violations"] == 0
    peak = np.concatenate([res.streamed["left"]["max_velocity"], res.streamed["right"]["max_velocity"]])
    assert np.all(peak <= res.path_limits.max_velocity * (1 + 1e-6)) and np.max(peak) > 0
    lo, hi = res.scene.robot.lower_limits, res.scene.robot.upper_limits
    assert np.all(measured >= lo - 1e-9) and np.all(measured <= hi + 1e-9)


def test_streaming_refuses_a_robot_that_is_not_where_the_scene_is():
    names = [f"j{k}" for k in range(14)]
    theta = np.zeros(14)
    assert control.start_mismatch(theta + np.radians(0.5), theta, names) is None
    far = theta.copy()
    far[3] = np.radians(5.0)
    why = control.start_mismatch(far, theta, names)
    assert "j3 is at 5.0 deg" in why and "before streaming" in why
    assert "no valid joint feedback" in control.start_mismatch(np.full(14, np.nan), theta, names)


def test_joints_csv_is_a_path_the_robot_can_follow(tmp_path):
    seq = sequence.load_sequence(SEQUENCES / "fig7_session.yaml")
    res = sequence.run_sequence(seq, tmp_path / "f7", time_scale=0.25)
    rows = list(csv.reader(open(tmp_path / "f7" / "joints.csv")))
    data = np.array([[float(v) for v in r] for r in rows[1:]])
    t, th = data[:, 0], data[:, 1:]
    lim = res.path_limits
    v = np.diff(th, axis=0) / np.diff(t)[:, None]
    assert np.max(np.abs(v) / lim.max_velocity) <= 1.0 + 1e-9  # in the session's time, run 4x faster
    tc = 0.5 * (t[1:] + t[:-1])
    a = np.diff(v, axis=0) / np.diff(tc)[:, None]
    assert np.max(np.abs(a) / lim.max_acceleration) <= 1.0 + 1e-6
    assert res.peak_speed_ratio() > 0.1  # the robot did move (0.23 of its limit measured on a loaded machine)
    errors = list(csv.reader(open(tmp_path / "f7" / "error.csv")))
    assert errors[0] == ["time_s", "mean_error_mm", "editing", "status", "stability_margin_per_s2", "snap_throughs"]
    words = {r[3].split(" (")[0] for r in errors[1:]}
    assert {"idle", "working", "converged"} <= words
    assert all(float(r[4]) > 0 for r in errors[1:])


def test_pose_command(tmp_path):
    out = tmp_path / "res"
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "pose", str(SEQUENCES / "fig4_frame.yaml"), "--out",
                        str(out), "--time-scale", "0.25"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "final: " in r.stdout and "of its limit" in r.stdout and (out / "error.png").is_file()
    bad = write(tmp_path, "steps:\n  - at: 0\n    clear: maybe\n")
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "pose", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "seq.yaml:3" in r.stderr
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "pose", str(tmp_path / "none.yaml")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "none.yaml" in r.stderr
