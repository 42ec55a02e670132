"""Scene files (pliant.scene_file, pliant.scenes.load_scene): any object and robot in YAML; the
default bar described as a file is the default scene bit for bit; every mistake is named with
its file and line."""

import shutil
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

import pliant
import pliant.sequence
from pliant.mesh import mesh_path, make_box, save_mesh
from pliant.scene_file import SceneFileError

# the shipped bar held as pliant.scenes.yumi_bar holds it: the last 2 cm of each end (each grasp
# frame's z points along the bar, toward the other gripper; the bar ends 1 cm beyond each frame)
BAR = """\
name: bar_from_file
robot: yumi
theta0: reference
object:
  mesh: bar.msh
  placement: between_grippers
  material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}
grips:
  left:
    link: gripper_l_grasp
    box: {center: [0, 0, 0], size: [0.04, 0.04, 0.0201]}
  right:
    link: gripper_r_grasp
    box: {center: [0, 0, 0], size: [0.04, 0.04, 0.0201]}
"""


@pytest.fixture
def folder(tmp_path):
    shutil.copy(mesh_path("bar_320x30x30.msh"), tmp_path / "bar.msh")
    return tmp_path


def write(folder, text, name="scene.yaml"):
    (folder / name).write_text(text)
    return folder / name


def test_the_default_bar_as_a_scene_file_is_the_default_scene(folder):
    a = pliant.scenes.yumi_bar()
    b = pliant.scenes.load_scene(write(folder, BAR))
    assert b.name == "bar_from_file" and b.info["grips"] == {"left": 32, "right": 32}
    np.testing.assert_array_equal(np.sort(a.core.grip_nodes), np.sort(b.core.grip_nodes))
    np.testing.assert_array_equal(a.mesh.rest_positions, b.mesh.rest_positions)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert b.validate().ok
    # placed along the grasp line, it takes centre-line targets like the bar
    assert b.centerline_target().num_stations == a.centerline_target().num_stations


def test_an_object_placed_by_hand_with_sphere_and_node_grips(folder):
    # a 300 x 60 x 10 mm plate held flat: a sphere around the left grasp point, node indices at the right
    save_mesh(folder / "plate.msh", make_box([0.30, 0.06, 0.01], [20, 4, 1]))
    plate = pliant.load_mesh(folder / "plate.msh")
    yumi = pliant.robots.yumi()
    T = yumi.link_pose(yumi.configurations["reference"], "gripper_r_grasp")
    # the plate's long side along world y (rotated 90 deg about z), centred between the grippers
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    X = plate.rest_positions @ R.T + [0.45, 0.0, 0.35]
    right = np.flatnonzero(X[:, 1] <= -0.135)
    assert np.linalg.norm(X[right] - T[:3, 3], axis=1).max() < 0.05
    text = f"""\
object:
  mesh: plate.msh
  placement: {{position: [0.45, 0.0, 0.35], rotation_deg: [0, 0, 90]}}
grips:
  left:
    link: gripper_l_grasp
    sphere: {{center: [0, 0, 0], radius: 0.02}}
  right:
    link: gripper_r_grasp
    nodes: {right.tolist()}
"""
    scene = pliant.scenes.load_scene(write(folder, text, "plate.yaml"))
    assert scene.name == "plate" and scene.axis is None
    np.testing.assert_allclose(scene.mesh.rest_positions, X, atol=1e-12)
    assert scene.info["grips"]["right"] == len(right) and scene.info["grips"]["left"] > 0
    assert scene.validate().ok
    # node targets work on it: lift its middle 1 cm
    node = scene.nearest_node([0.45, 0.0, 0.35])
    r = pliant.control.minimize(scene, scene.objective(scene.node_targets([node], [scene.positions[node] + [0, 0, 0.01]])))
    assert r.status == pliant.control.OptimizerStatus.CONVERGED and r.mean_error_mm < 0.5


@pytest.mark.parametrize("change, words", [
    (lambda t: t + "colour: red\n", ":15: unknown key 'colour' in the scene file"),
    (lambda t: t.replace("gripper_r_grasp", "gripper_x"), ":13: grip 'right': the robot has no link 'gripper_x'"),
    (lambda t: t.replace("size: [0.04, 0.04, 0.0201]}\n  right", "size: [0.04, 0.04, 0.0201]}\n    nodes: [1]\n  right"),
     "grip 'left' needs exactly one region: box, sphere or nodes (got box, nodes)"),
    (lambda t: t.replace("center: [0, 0, 0], size: [0.04, 0.04, 0.0201]}\n  right",
                         "center: [0, 0, -0.05], size: [0.04, 0.04, 0.0201]}\n  right"),
     "grip 'left': its box selects no node of the object (the nearest node is 30.0 mm outside it"),
    (lambda t: t.replace("box: {center: [0, 0, 0], size: [0.04, 0.04, 0.0201]}\n  right",
                         "sphere: {center: [0, 0, 0.15], radius: 0.2}\n  right"),
     "grips 'left' and 'right' both hold node"),
    (lambda t: t.replace("theta0: reference", "theta0: sideways"), ":3: theta0: the robot has no configuration 'sideways'"),
    (lambda t: t.replace("theta0: reference", "theta0: [500, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]"),
     ":3: theta0 is outside the joint limits"),
    (lambda t: t.replace("mesh: bar.msh", "mesh: missing.msh"), ":5: object: mesh file"),
    (lambda t: t.replace("density: 40}", "density: -40}"), ":7: material: density must be a positive finite number"),
    (lambda t: t.replace("robot: yumi", "robot: !!python/object/apply:os.system [ls]"), ":2: unsupported YAML tag"),
    (lambda t: t.replace("name: bar_from_file\n", "name: a\nname: b\n"), ":2: duplicate key 'name'"),
    (lambda t: t.split("grips:")[0], "missing key 'grips'"),
    (lambda t: t.replace("placement: between_grippers", "placement: {position: [0, 0], rotation_deg: [0, 0, 0]}"),
     "placement: position must be 3 finite numbers"),
])
def test_mistakes_are_named_with_file_and_line(folder, change, words):
    path = write(folder, change(BAR))
    with pytest.raises(SceneFileError) as e:
        pliant.scenes.load_scene(path)
    assert str(path) in str(e.value) and words in str(e.value), str(e.value)


def test_the_cli_takes_scene_files(folder):
    path = write(folder, BAR)
    r = subprocess.run([sys.executable, "-m", "pliant.cli", "demo", "--scene", str(path)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "bar_from_file" in r.stdout and "left 32 nodes, right 32 nodes" in r.stdout and "CONVERGED" in r.stdout
    bad = write(folder, BAR.replace("gripper_r_grasp", "gripper_x"), "bad.yaml")
    for cmd in (["demo", "--scene", str(bad)], ["gui", "--scene", str(bad), "--duration", "1", "--port", "0"]):
        r = subprocess.run([sys.executable, "-m", "pliant.cli", *cmd], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "Traceback" not in r.stderr, (cmd, r.stderr)
        assert "bad.yaml:13: grip 'right': the robot has no link 'gripper_x'" in r.stderr, r.stderr


def test_a_sequence_names_a_scene_file(folder):
    write(folder, BAR)
    seq_text = "scene: scene.yaml\nsteps:\n  - at: 0.0\n    targets:\n      - {near: [0.45, 0.0, 0.35], offset: [0, 0, 0.01]}\n"
    seq = pliant.sequence.load_sequence(write(folder, seq_text, "seq.yaml"))
    assert seq.scene == {"scene_file": str(folder / "scene.yaml")}
    from pliant.sequence import build_scene

    assert build_scene(seq.scene).name == "bar_from_file"
    with pytest.raises(pliant.sequence.SequenceError, match=r"seq2.yaml:1: scene file .*nope.yaml' does not exist"):
        pliant.sequence.load_sequence(write(folder, seq_text.replace("scene.yaml", "nope.yaml"), "seq2.yaml"))
    write(folder, BAR.replace("gripper_r_grasp", "gripper_x"), "bad.yaml")
    with pytest.raises(SceneFileError, match=r"bad.yaml:13: grip 'right'"):
        pliant.sequence.load_sequence(write(folder, seq_text.replace("scene.yaml", "bad.yaml"), "seq3.yaml"))


@pytest.mark.parametrize("name, grips", [("u_part", 36), ("ring", 15), ("plate", 54)])
def test_the_shipped_example_objects_are_held_and_posed(name, grips):
    folder = pliant.data.meshes_dir() / "objects"
    scene = pliant.scenes.load_scene(folder / f"{name}.yaml")
    assert scene.name == name and scene.info["grips"] == {"left": grips, "right": grips}
    report = scene.validate()  # an equilibrium, the grips holding within 0.1 mm, no collision
    assert report.ok, report.failures
    node = scene.nearest_node(scene.positions.mean(axis=0))
    target = scene.positions[node] + [0.0, 0.0, 0.02]
    r = pliant.control.minimize(scene, scene.objective(scene.node_targets([node], [target])))
    assert r.status == pliant.control.OptimizerStatus.CONVERGED and r.mean_error_mm < 0.5, r.brief_report()
    seq = pliant.sequence.load_sequence(pliant.data.meshes_dir() / "sequences" / f"{name}.yaml")
    assert Path(seq.scene["scene_file"]).resolve() == (folder / f"{name}.yaml").resolve()


def test_the_u_part_sequence_reaches_its_targets(tmp_path):
    seq = pliant.sequence.load_sequence(pliant.data.meshes_dir() / "sequences" / "u_part.yaml")
    result = pliant.sequence.run_sequence(seq, tmp_path / "out", time_scale=0.25)
    assert result.final_status == "converged" and result.final_error < 5e-4, (result.final_status, result.final_error)
    assert result.peak_speed_ratio() <= 1.0 + 1e-9
