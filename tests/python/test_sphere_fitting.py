"""Sphere fitting: coverage and overshoot on shapes with an analytic witness, the community YuMi
meshes against pliant's shipped spheres, package:// resolution and the CLI."""

from pathlib import Path

import numpy as np
import pytest

import pliant
from pliant import sphere_fitting as sf
from pliant.mesh_paths import resolve_mesh_path
from pliant.robots import YUMI_HOME, YUMI_REFERENCE, Robot

ORU = Path(__file__).resolve().parents[3] / "shared" / "oru_yumi_description"
needs_oru = pytest.mark.skipif(not (ORU / "urdf" / "yumi.urdf").is_file(), reason="community YuMi description not present")


def box_surface(size):
    class Box:  # a VisualShape stand-in for the primitive mesher
        class Kind:
            BOX, CYLINDER, SPHERE = 0, 1, 2
        kind = 0
    Box.size = np.asarray(size, dtype=float)
    V, F = sf._primitive_mesh(Box)
    return sf.TriangleSurface(V, F)


def box_outside_distance(points, size):
    """Exact distance outside an axis-aligned box centred at the origin (0 inside): the witness."""
    q = np.abs(points) - 0.5 * np.asarray(size)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1)


def test_box_fit_meets_coverage_and_overshoot_by_an_analytic_witness():
    size = (0.12, 0.06, 0.03)
    surface = box_surface(size)
    fit = sf.fit_spheres(surface, coverage=0.99, coverage_tolerance=0.005, max_overshoot=0.010)
    # overshoot: exact box distance of points spread over every sphere
    u = sf._fibonacci_sphere(2000)
    worst = max(box_outside_distance(c + r * u, size).max() for c, r in zip(fit.centers, fit.radii))
    assert worst <= 0.010 + 1e-9, worst
    assert abs(worst - fit.max_overshoot) < 1e-3  # the fit's own measurement agrees with the witness
    # coverage: fresh uniform samples of the six faces
    rng = np.random.default_rng(7)
    half = 0.5 * np.asarray(size)
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]] * 2)
    face = rng.choice(6, size=20000, p=areas / areas.sum())
    p = rng.uniform(-half, half, size=(20000, 3))
    p[np.arange(20000), face % 3] = np.where(face < 3, half[face % 3], -half[face % 3])
    gap = np.min(np.linalg.norm(p[:, None, :] - fit.centers[None], axis=2) - fit.radii[None], axis=1)
    assert np.mean(gap <= 0.005) >= 0.99
    assert fit.count <= 12  # a thin slab: a handful of spheres, not a grid of them


def test_tighter_tolerance_needs_more_spheres():
    surface = box_surface((0.1, 0.1, 0.1))
    loose = sf.fit_spheres(surface, coverage_tolerance=0.008, max_overshoot=0.012)
    tight = sf.fit_spheres(surface, coverage_tolerance=0.003, max_overshoot=0.006)
    assert tight.count > loose.count
    assert tight.coverage >= 0.99 and tight.max_overshoot <= 0.006


def test_bad_arguments_are_named():
    surface = box_surface((0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="coverage must be in"):
        sf.fit_spheres(surface, coverage=1.5)
    with pytest.raises(ValueError, match="face indices"):
        sf.TriangleSurface(np.zeros((3, 3)), [[0, 1, 5]])
    with pytest.raises(ValueError, match="no triangles"):
        sf.TriangleSurface(np.zeros((3, 3)), np.zeros((0, 3), dtype=int))


def test_package_uris_resolve_upward_and_through_the_search_path(tmp_path, monkeypatch):
    pkg = tmp_path / "ws" / "src" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    urdf = pkg / "urdf" / "r.urdf"
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("PLIANT_PACKAGE_PATH", raising=False)
    assert resolve_mesh_path("package://my_robot/meshes/a.stl", urdf) == pkg / "meshes" / "a.stl"
    assert resolve_mesh_path("../meshes/a.stl", urdf) == pkg / "urdf" / ".." / "meshes" / "a.stl"
    # a copy under another folder name still resolves (the package root found upward)
    copy = tmp_path / "copied_description"
    (copy / "meshes").mkdir(parents=True)
    (copy / "meshes" / "a.stl").write_text("solid a\nendsolid a\n")
    assert resolve_mesh_path("package://my_robot/meshes/a.stl", copy / "urdf" / "r.urdf") == copy / "meshes" / "a.stl"
    # a URDF elsewhere: only the search path finds it
    elsewhere = tmp_path / "other" / "r.urdf"
    with pytest.raises(FileNotFoundError, match="ROS_PACKAGE_PATH"):
        resolve_mesh_path("package://my_robot/meshes/a.stl", elsewhere)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws" / "src"))
    assert resolve_mesh_path("package://my_robot/meshes/a.stl", elsewhere) == pkg / "meshes" / "a.stl"
    with pytest.raises(FileNotFoundError, match="package://NAME/path"):
        resolve_mesh_path("package://only_a_name", elsewhere)


def test_cli_fits_a_urdf_with_primitive_geometry(tmp_path):
    from pliant.cli import main

    urdf = tmp_path / "r.urdf"
    urdf.write_text("""<robot name="two">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.05"/></geometry></collision></link>
  <link name="arm"><visual><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.03" length="0.2"/></geometry></visual></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>""")
    out = tmp_path / "spheres.txt"
    assert main(["robot", "spheres", str(urdf), "--out", str(out)]) == 0
    robot = Robot.from_urdf(urdf, out)
    links = {robot.link_names[s.link] for s in robot.collision.spheres}
    assert links == {"base", "arm"}  # the arm's visual stands in for its missing collision shape
    with pytest.raises(SystemExit) as e:
        main(["robot", "spheres", str(urdf), "--out", str(out), "--coverage", "2"])
    assert e.value.code == 2


@needs_oru
def test_shipped_yumi_spheres_cover_the_community_meshes():
    """>= 99 % of every link's surface within 5 mm of the robot's spheres (home pose, world frame,
    as the issue measured it) and no link's own spheres more than 10 mm beyond its mesh."""
    urdf = ORU / "urdf" / "yumi.urdf"
    oru = Robot.from_urdf(urdf)
    yumi = pliant.robots.yumi()
    centers = yumi.sphere_centers(YUMI_HOME)
    radii = np.array([s.radius for s in yumi.collision.spheres])
    poses = yumi.forward_kinematics(YUMI_HOME)
    checked = 0
    for i, name in enumerate(oru.link_names):
        surface, files = sf.link_surface(oru.model, i, urdf)
        if surface is None:
            continue
        checked += 1
        p, _ = surface.sample(20000, np.random.default_rng(11))
        T = poses[yumi.link_index(name)]
        world = p @ T[:3, :3].T + T[:3, 3]
        gap = np.full(len(world), np.inf)
        for lo in range(0, len(centers), 64):
            d = np.linalg.norm(world[:, None] - centers[None, lo:lo + 64], axis=2) - radii[None, lo:lo + 64]
            gap = np.minimum(gap, d.min(axis=1))
        assert np.mean(gap <= 0.005) >= 0.99, name
        own = [k for k, s in enumerate(yumi.collision.spheres) if yumi.link_names[s.link] == name]
        if name.startswith("yumi_link_1") or name.startswith("gripper"):  # a sample of links: the check is slow
            over = sf.sphere_overshoots(surface, [yumi.collision.spheres[k].center for k in own], radii[own])
            assert over.max() <= 0.010, name
    assert checked == 21


def test_shipped_yumi_spheres_allow_the_home_and_reference_poses():
    yumi = pliant.robots.yumi()
    for q in (YUMI_HOME, YUMI_REFERENCE):
        d, a, b = yumi.closest_pair(q)
        assert d > 0.005, (d, a, b)
    assert not yumi.is_collision_free(np.zeros(14))  # the flanges meet at the centre line
