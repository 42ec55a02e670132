"""Objects of several materials: region labels through the mesh files, scene files' ``regions:``,
per-region parameters in the scene, calibration of each region's E, and the exports."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pliant
from pliant import calibrate as C
from pliant.mesh import load_mesh, make_bar, make_bar_with_insert, place_mesh, save_mesh, with_regions
from pliant.scene_file import SceneFileError
from pliant.scenes import load_scene
from pliant.statics import Material

INSERT = pliant.data.meshes_dir() / "objects" / "bar_with_insert.yaml"


@pytest.mark.parametrize("suffix, names", [(".msh", ["foam", "insert"]), (".vtu", ["1", "2"]), (".mesh", ["1", "2"])])
def test_regions_survive_every_mesh_format(tmp_path, suffix, names):
    mesh = make_bar_with_insert()
    path = tmp_path / f"bar{suffix}"
    save_mesh(path, mesh)
    back = load_mesh(path, regions=True)
    # only Gmsh files carry names ($PhysicalNames); the others keep the labels 1, 2
    assert list(back.region_names) == names
    np.testing.assert_array_equal(back.element_regions, mesh.element_regions)
    assert np.bincount(back.element_regions).tolist() == [1080, 378]
    # read without regions: one material, as before
    assert load_mesh(path).num_regions == 1
    # placing a mesh keeps its regions
    assert list(place_mesh(mesh, np.eye(3), [0, 0, 0.3]).region_names) == ["foam", "insert"]


def test_bad_region_labels_are_named(tmp_path):
    bar = make_bar()
    save_mesh(tmp_path / "plain.msh", bar)
    with pytest.raises(ValueError, match=r"plain.msh: the mesh has no material regions"):
        load_mesh(tmp_path / "plain.msh", regions=True)
    labels = np.zeros(bar.num_tets, dtype=np.int64)
    with pytest.raises(ValueError, match="region 'b' has no element"):
        with_regions(bar, labels, ["a", "b"])
    with pytest.raises(ValueError, match="element 3 is in region 7"):
        labels[3] = 7
        with_regions(bar, labels, ["a"])
    with pytest.raises(ValueError, match="contains whitespace or a comma"):
        with_regions(bar, np.zeros(bar.num_tets, dtype=np.int64), ["soft,foam"])


def write_scene(folder, regions: str) -> str:
    text = INSERT.read_text().replace("mesh: bar_with_insert.msh", f"mesh: {INSERT.parent / 'bar_with_insert.msh'}")
    text = text.replace("    insert: {youngs_modulus: 150e3, density: 60}\n", regions)
    path = folder / "scene.yaml"
    path.write_text(text)
    return path


def test_the_scene_file_gives_each_region_its_material(tmp_path):
    scene = load_scene(INSERT)
    assert list(scene.mesh.region_names) == ["foam", "insert"]
    (foam, insert) = scene.materials
    assert (foam.youngs_modulus, foam.density) == (50e3, 40.0)
    assert (insert.youngs_modulus, insert.poisson_ratio, insert.density) == (150e3, 0.3, 60.0)
    assert scene.info["grips"] == {"left": 32, "right": 32}
    assert scene.validate().ok
    names = list(scene.core.parameter_names())
    assert names[:7] == ["youngs_modulus_foam", "poisson_ratio_foam", "density_foam", "youngs_modulus_insert",
                         "poisson_ratio_insert", "density_insert", "grip_stiffness"]
    # the weight counts each region's density
    volumes = np.bincount(scene.mesh.element_regions, weights=scene.mesh.rest_volumes)
    assert scene.validate().weight == pytest.approx((40 * volumes[0] + 60 * volumes[1]) * 9.81, rel=1e-12)

    # the stiff insert strains less than the same elements of a plain bar bent the same way, and
    # the shape differs by about a millimetre
    plain = load_scene(INSERT, material=Material())
    assert [m.youngs_modulus for m in plain.materials] == [50e3, 50e3]
    theta = C.example_poses(scene)[2]
    assert scene.solve(theta).converged and plain.solve(theta).converged
    inside = np.asarray(scene.mesh.element_regions) == 1
    strain = [np.abs(np.asarray(s.core.volume_ratios()) - 1)[inside].max() for s in (scene, plain)]
    assert strain[0] < 0.5 * strain[1], strain
    assert np.linalg.norm(scene.positions - plain.positions, axis=1).max() > 5e-4

    with pytest.raises(SceneFileError, match=r"scene.yaml:\d+: regions: the mesh has no region 'core' \(it has: foam, insert\)"):
        load_scene(write_scene(tmp_path, "    core: {youngs_modulus: 150e3}\n"))
    with pytest.raises(SceneFileError, match=r"scene.yaml:\d+: .*poisson_ratio"):
        load_scene(write_scene(tmp_path, "    insert: {poisson_ratio: 0.7}\n"))
    text = INSERT.read_text().replace("mesh: bar_with_insert.msh", "mesh: plain.msh")
    save_mesh(tmp_path / "plain.msh", make_bar())
    (tmp_path / "plain.yaml").write_text(text)
    with pytest.raises(SceneFileError, match=r"plain.yaml:\d+: object: mesh: .*no material regions"):
        load_scene(tmp_path / "plain.yaml")


def test_scene_parameters_of_several_materials():
    scene = load_scene(INSERT)
    p = scene.core.parameters
    assert len(p.materials) == 2
    with pytest.raises(ValueError, match="2 material regions; use materials"):
        p.material  # noqa: B018
    v = np.asarray(p.to_vector())
    assert v.shape == (3 * 2 + 1 + 6,)
    back = pliant.control.SceneParameters.from_vector(v, 2, 2)
    np.testing.assert_array_equal(back.to_vector(), v)
    one = pliant.control.SceneParameters.from_vector(np.r_[v[:3], v[6:]], 2)
    with pytest.raises(ValueError, match="number of materials"):
        scene.core.set_parameters(one)
    # a single-material scene's material stays editable in place
    bar = pliant.scenes.yumi_bar()
    q = bar.core.parameters
    q.material.youngs_modulus = 42e3
    assert q.materials[0].youngs_modulus == 42e3


def test_each_regions_modulus_is_recovered_by_calibration(tmp_path):
    scene = load_scene(INSERT)
    truth = scene.core.parameters
    truth.materials = [Material(42e3, 0.3, 40), Material(120e3, 0.3, 60)]
    markers = C.surface_markers(scene.mesh, 20, seed=1)
    poses = C.example_poses(scene)
    exact = C.synthetic_observations(scene, poses, markers, truth=truth)
    r = C.calibrate(scene, exact, fit="E_foam,E_insert")
    assert r.converged
    assert r.values["youngs_modulus_foam"] == pytest.approx(42e3, rel=5e-3)
    assert r.values["youngs_modulus_insert"] == pytest.approx(120e3, rel=5e-3)
    # with 0.3 mm of noise: within the reported two standard deviations
    noisy = C.synthetic_observations(scene, poses, markers, truth=truth, noise=3e-4, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", C.CalibrationWarning)
        r = C.calibrate(scene, noisy, fit=("E_foam", "E_insert"))
    for name, true in (("youngs_modulus_foam", 42e3), ("youngs_modulus_insert", 120e3)):
        assert abs(r.values[name] - true) < 2 * r.std[name], (name, r.values[name], r.std[name])
    # "E" is ambiguous here, and the error says which names there are
    with pytest.raises(ValueError, match=r"2 material regions \(foam, insert\): name the region.*E_foam"):
        C.calibrate(scene, exact, fit="E")
    # the fitted scene file keeps every region's material, and loads back with them
    out = tmp_path / "fitted.yaml"
    C.write_fitted_scene(out, scene, r)
    fitted = load_scene(out)
    assert [m.youngs_modulus for m in fitted.materials] == pytest.approx(
        [r.values["youngs_modulus_foam"], r.values["youngs_modulus_insert"]], rel=1e-12)
    assert fitted.materials[1].density == 60.0


def test_the_export_names_each_elements_material(tmp_path):
    scene = load_scene(INSERT)
    path = tmp_path / "state.npz"
    pliant.export.export_scene(path, scene)
    data = np.load(path)
    np.testing.assert_array_equal(data["youngs_modulus"], [50e3, 150e3])
    np.testing.assert_array_equal(data["element_regions"], scene.mesh.element_regions)
    assert list(data["region_names"]) == ["foam", "insert"]


def test_cli_fits_each_regions_modulus(tmp_path):
    import subprocess
    import sys

    scene = load_scene(INSERT)
    truth = scene.core.parameters
    truth.materials = [Material(42e3, 0.3, 40), Material(120e3, 0.3, 60)]
    obs = C.synthetic_observations(scene, C.example_poses(scene), C.surface_markers(scene.mesh, 20, seed=1), truth=truth)
    csv, out = tmp_path / "obs.csv", tmp_path / "fitted.yaml"
    C.write_observations(csv, obs, scene)
    p = subprocess.run([sys.executable, "-m", "pliant.cli", "calibrate", str(csv), "--scene", str(INSERT), "--fit",
                        "E_foam,E_insert", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "youngs_modulus_insert" in p.stdout
    fitted = load_scene(out)
    assert [m.youngs_modulus for m in fitted.materials] == pytest.approx([42e3, 120e3], rel=5e-3)
    p = subprocess.run([sys.executable, "-m", "pliant.cli", "calibrate", str(csv), "--scene", str(INSERT), "--fit", "E",
                        "--out", str(tmp_path / "x.yaml")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "name the region" in p.stderr, (p.returncode, p.stderr)


def test_a_study_sweeps_one_regions_modulus_and_keeps_the_scenes_other_values(tmp_path):
    from pliant import sweep

    study_file = tmp_path / "study.yaml"
    study_file.write_text(f"scene: {INSERT}\njob: {{lift: 0.01}}\noptimizer: {{method: gauss_newton, max_iterations: 30}}\n"
                          "grid:\n  youngs_modulus_insert: [100e3, 300e3]\n")
    study = sweep.load_study(study_file)
    assert study.varied == ["youngs_modulus_insert"]
    task = study.tasks[1]
    scene = sweep._task_scene(task)
    # the insert's E is the task's; its density and the foam's values are the scene file's
    assert [(m.youngs_modulus, m.density) for m in scene.materials] == [(50e3, 40.0), (300e3, 60.0)]
    rows = [sweep.run_task(t) for t in study.tasks]
    assert all(r["status"] == "converged" for r in rows), rows
    # a region the object lacks, or a per-region key on an object of one material, is named
    study_file.write_text(f"scene: {INSERT}\njob: {{lift: 0.01}}\ngrid:\n  youngs_modulus_core: [1e5]\n")
    with pytest.raises(sweep.StudyError, match=r"study.yaml:4: unknown parameter 'youngs_modulus_core'.*foam, insert"):
        sweep.load_study(study_file)
    study_file.write_text("scene: bar\njob: {lift: 0.01}\ngrid:\n  density_insert: [50]\n")
    with pytest.raises(sweep.StudyError, match="the object has one material"):
        sweep.load_study(study_file)


def test_the_closed_loop_corrects_each_regions_modulus_while_the_controller_runs():
    import time

    model = load_scene(INSERT)
    real = model.core.twin()
    truth = model.core.parameters
    truth.materials = [Material(35e3, 0.3, 40), Material(100e3, 0.3, 60)]
    assert real.set_parameters(truth).converged
    markers = C.surface_markers(model.mesh, 20, seed=1)
    node = model.nearest_node(model.positions.mean(axis=0) + [0.0, 0.0, 0.015])
    target = model.positions[node] + [0.0, 0.0, 0.03]
    ctl = pliant.control.Controller(model)
    loop = C.ClosedLoop(ctl, fit="E_foam,E_insert")
    with pytest.raises(ValueError, match="name the region"):
        C.ClosedLoop(ctl, fit="E")
    with ctl:
        ctl.set_target(node, target)
        end = time.monotonic() + 60
        while not ctl.settled and time.monotonic() < end:
            time.sleep(0.01)
        state = ctl.state
        assert real.solve(state.theta).converged
        result = loop.observe(state.theta, markers, np.array([m.position(real.positions) for m in markers]))
        assert result.values["youngs_modulus_foam"] == pytest.approx(35e3, rel=5e-3)
        assert result.values["youngs_modulus_insert"] == pytest.approx(100e3, rel=2e-2)
        end = time.monotonic() + 60
        while ctl.state.parameters_version < 1 and time.monotonic() < end:
            time.sleep(0.01)
        assert ctl.state.parameters_version == 1 and ctl.state.parameters_error == ""
        one = model.core.parameters
        one.materials = one.materials[:1]
        with pytest.raises(ValueError, match="number of materials"):
            ctl.set_parameters(one)
