"""Object-robot clearance through the scene: on by default, reported by validate(), and its
gradient through the bindings against finite differences."""

import numpy as np
import pytest

import pliant
from pliant import control


@pytest.fixture(scope="module")
def scene():
    s = pliant.scenes.yumi_bar()
    s.solve()
    return s


def test_clearance_is_on_by_default_and_leaves_the_grips_out(scene):
    names = [t.name for t in scene.objective(scene.centerline_target()).terms]
    assert "clearance_barrier" in names
    assert "clearance_barrier" not in [t.name for t in scene.objective(clearance=False).terms]
    b = scene.clearance_barrier()
    gripped = set(np.asarray(scene.core.grip_nodes).tolist())
    assert gripped and not gripped & set(np.asarray(b.nodes).tolist())
    surface = set(np.unique(np.asarray(scene.mesh.boundary_faces())).tolist())
    assert set(np.asarray(b.nodes).tolist()) == surface - gripped


def test_validate_reports_the_clearance(scene):
    report = scene.validate()
    assert 0.05 < report.object_clearance < 0.5  # the bar hangs in front of the body, clear of the arms
    assert report.object_clearance_link.startswith("yumi_")
    assert "object clearance" in str(report) and report.ok


def test_a_node_pushed_into_a_link_is_reported_and_penalised(scene):
    b = scene.clearance_barrier()
    x = np.ascontiguousarray(scene.positions).copy()
    theta = scene.theta
    # move one surface node well inside a sphere of the left forearm (not onto its centre, where
    # the distance has no gradient)
    robot = scene.robot
    k = next(i for i, s in enumerate(robot.collision.spheres) if robot.link_names[s.link] == "yumi_link_4_l")
    node = int(np.asarray(b.nodes)[0])
    x[node] = robot.sphere_centers(theta)[k] + 0.4 * robot.collision.spheres[k].radius * np.array([0.6, 0.0, 0.8])
    flat = x.reshape(-1)
    d, n, link = b.clearance(flat, theta)
    assert n == node and d < -0.01 and robot.link_names[link] in ("yumi_link_4_l", "yumi_link_3_l", "yumi_link_5_l")
    assert b.value(flat, theta) > 0.0
    # gradient in x of the moved node and in theta against central differences of the value
    gx, gt = b.gradients(flat, theta)
    h = 1e-7
    for i in range(3 * node, 3 * node + 3):
        e = np.zeros_like(flat)
        e[i] = h
        fd = (b.value(flat + e, theta) - b.value(flat - e, theta)) / (2 * h)
        assert abs(gx[i] - fd) < 1e-5 * (1 + abs(fd))
    for j in (0, 3, 6):
        e = np.zeros(14)
        e[j] = h
        fd = (b.value(flat, theta + e) - b.value(flat, theta - e)) / (2 * h)
        assert abs(gt[j] - fd) < 1e-5 * (1 + abs(fd))
    assert np.linalg.norm(gt) > 1.0
