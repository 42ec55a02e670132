"""Robot kinematics through the bindings, and pliant's YuMi model against the fact sheet."""

import numpy as np
import pytest

import pliant
from pliant.robots import YUMI_HOME, Robot


@pytest.fixture(scope="module")
def yumi():
    return pliant.robots.yumi()


def random_q(robot, rng):
    lo, hi = robot.lower_limits, robot.upper_limits
    return lo + (hi - lo) * rng.uniform(0.05, 0.95, size=robot.nq)


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def transform(xyz, rpy):
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(*rpy)
    T[:3, 3] = xyz
    return T


def rot_z(a):
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


# yumi_facts.md section 3 and 4: (xyz, rpy) of the seven joints of each arm, chain order
H = np.pi / 2
ARM_TAIL = [((0.03, 0, 0.1), (H, 0, 0)), ((-0.03, 0.17283, 0), (-H, 0, 0)), ((-0.04188, 0, 0.07873), (H, -H, 0)),
            ((0.0405, 0.16461, 0), (-H, 0, 0)), ((-0.027, 0, 0.10039), (H, 0, 0)), ((0.027, 0.029, 0), (-H, 0, 0))]
MOUNT = {"l": ((0.05355, 0.07250, 0.41492), (0.9781, -0.5716, 2.3180)),
         "r": ((0.05355, -0.07250, 0.41492), (-0.9795, -0.5682, -2.3155))}


def hand_fk_link7(side, q7):
    """World pose of yumi_link_7_<side> from the fact sheet's table, independent of pliant's FK."""
    T = transform((0, 0, 0.1), (0, 0, 0))  # world -> yumi_body
    for (xyz, rpy), angle in zip([MOUNT[side]] + ARM_TAIL, q7):
        T = T @ transform(xyz, rpy) @ rot_z(angle)
    return T


def test_names_shapes_and_order(yumi):
    assert yumi.nq == 14
    assert yumi.joint_names[:7] == ["yumi_joint_1_l", "yumi_joint_2_l", "yumi_joint_7_l", "yumi_joint_3_l",
                                    "yumi_joint_4_l", "yumi_joint_5_l", "yumi_joint_6_l"]
    assert yumi.joint_names[7:] == [n.replace("_l", "_r") for n in yumi.joint_names[:7]]
    poses = yumi.forward_kinematics(YUMI_HOME)
    assert poses.shape == (len(yumi.link_names), 4, 4)
    assert yumi.link_names[0] == "world"
    np.testing.assert_allclose(poses[:, 3], np.tile([0, 0, 0, 1.0], (len(poses), 1)))
    assert [a for a in yumi.controller_axes[:7]] == [("left", k) for k in (1, 2, 7, 3, 4, 5, 6)]


def test_fk_matches_hand_computation_from_the_fact_sheet(yumi):
    rng = np.random.default_rng(4)
    for q in [np.zeros(14), YUMI_HOME, yumi.configurations["reference"]] + [random_q(yumi, rng) for _ in range(5)]:
        poses = yumi.forward_kinematics(q)
        for side, sl in (("l", slice(0, 7)), ("r", slice(7, 14))):
            T = poses[yumi.link_index(f"yumi_link_7_{side}")]
            np.testing.assert_allclose(T, hand_fk_link7(side, q[sl]), atol=1e-12)


def test_fk_zero_and_home_against_published_positions(yumi):
    # fact sheet section 4d, yumi_body frame (world = body + 0.1 m in z), 5 decimals
    origins = {"yumi_link_1_l": (0.05355, 0.07250, 0.41492), "yumi_link_2_l": (0.11779, 0.12521, 0.47813),
               "yumi_link_3_l": (0.27559, 0.16581, 0.54310), "yumi_link_4_l": (0.36360, 0.16689, 0.55743),
               "yumi_link_5_l": (0.49064, 0.07918, 0.48740), "yumi_link_6_l": (0.52605, 0.00801, 0.42041),
               "yumi_link_7_l": (0.56460, -0.00065, 0.41741)}
    poses = yumi.forward_kinematics(np.zeros(14))
    for link, p in origins.items():
        np.testing.assert_allclose(poses[yumi.link_index(link)][:3, 3], np.add(p, [0, 0, 0.1]), atol=1e-5, err_msg=link)
    np.testing.assert_allclose(poses[yumi.link_index("yumi_link_1_l")][:3, 2], [0.81383, 0.34199, 0.46980], atol=1e-5)
    # ABB home pose, section 4d: link_7 origins
    poses = yumi.forward_kinematics(YUMI_HOME)
    np.testing.assert_allclose(poses[yumi.link_index("yumi_link_7_l")][:3, 3], [-0.0164, 0.1846, 0.3006], atol=1e-4)
    np.testing.assert_allclose(poses[yumi.link_index("yumi_link_7_r")][:3, 3], [-0.0159, -0.1840, 0.3001], atol=1e-4)


def test_jacobians_match_finite_differences(yumi):
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(3):
        q = random_q(yumi, rng)
        for link in ("gripper_l_grasp", "yumi_link_4_r", "gripper_r_finger_l"):
            p = rng.uniform(-0.05, 0.05, 3)
            J = yumi.point_jacobian(q, link, p)
            F = yumi.frame_jacobian(q, link)
            np.testing.assert_array_equal(F, yumi.frame_jacobian(q, link, np.eye(4)))  # both bindings
            P = yumi.points_jacobian(q, link, np.vstack([p, np.zeros(3)]))
            np.testing.assert_allclose(P[:3], J, atol=1e-15)
            np.testing.assert_allclose(P[3:], F[:3], atol=1e-15)
            for k in range(14):
                e = np.zeros(14)
                e[k] = h
                Tp, Tm = yumi.link_pose(q + e, link), yumi.link_pose(q - e, link)
                fd = ((Tp[:3, :3] @ p + Tp[:3, 3]) - (Tm[:3, :3] @ p + Tm[:3, 3])) / (2 * h)
                np.testing.assert_allclose(J[:, k], fd, atol=1e-8)
                W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ yumi.link_pose(q, link)[:3, :3].T
                np.testing.assert_allclose(F[3:, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


def test_kinematics_in_one_call_equals_the_separate_calls(yumi):
    rng = np.random.default_rng(3)
    links = ["gripper_l_grasp", "yumi_link_4_r", "gripper_r_grasp"]
    for _ in range(3):
        q = random_q(yumi, rng)
        poses, jacobians = yumi.kinematics(q, links)
        np.testing.assert_array_equal(poses, yumi.forward_kinematics(q))
        assert jacobians.shape == (3, 6, 14)
        for k, link in enumerate(links):
            np.testing.assert_array_equal(jacobians[k], yumi.frame_jacobian(q, link))
        poses[:] = np.nan  # results are the caller's: the next call is not affected
        again, _ = yumi.kinematics(q, links)
        assert np.isfinite(again).all()
    by_index, _ = yumi.kinematics(q, tuple(yumi.link_index(name) for name in links))
    np.testing.assert_array_equal(by_index, yumi.forward_kinematics(q))
    with pytest.raises(TypeError, match="sequence of link"):
        yumi.kinematics(q, "gripper_l_grasp")
    with pytest.raises(KeyError, match="no link"):
        yumi.kinematics(q, ["no_such_link"])
    with pytest.raises(ValueError, match="14 entries"):
        yumi.kinematics(q[:3], links)
    with pytest.raises(ValueError, match="NaN"):
        yumi.kinematics(np.full(14, np.nan), links)


def test_collision_distance_jacobian_matches_finite_differences(yumi):
    q = yumi.configurations["reference"]
    d = yumi.collision_distances(q)
    J = yumi.collision_distance_jacobian(q)
    close = np.argsort(d)[:50]
    h = 1e-7
    for k in range(14):
        e = np.zeros(14)
        e[k] = h
        fd = (yumi.collision_distances(q + e) - yumi.collision_distances(q - e)) / (2 * h)
        np.testing.assert_allclose(J[close, k], fd[close], atol=1e-6)


def test_reference_pose_holds_a_bar(yumi):
    q = yumi.configurations["reference"]
    assert yumi.within_limits(q)
    dist, a, b = yumi.closest_pair(q)
    assert dist > 0.005, (dist, a, b)
    Tl = yumi.link_pose(q, "gripper_l_grasp")
    Tr = yumi.link_pose(q, "gripper_r_grasp")
    gap = Tr[:3, 3] - Tl[:3, 3]
    assert np.linalg.norm(gap) == pytest.approx(0.30, abs=1e-6)
    # the approach axes face each other along the line between the grasp points
    np.testing.assert_allclose(Tl[:3, 2], gap / np.linalg.norm(gap), atol=1e-6)
    np.testing.assert_allclose(Tr[:3, 2], -gap / np.linalg.norm(gap), atol=1e-6)
    np.testing.assert_allclose(Tl[:3, 3], [0.45, 0.15, 0.35], atol=1e-6)  # in front of the body
    np.testing.assert_allclose(Tl[:3, 0], [0, 0, 1], atol=1e-6)  # fingers close vertically
    assert yumi.is_collision_free(YUMI_HOME)


def test_overlapping_arms_are_reported(yumi):
    # put the left grasp point where the right one is: the two grippers overlap
    q = yumi.configurations["reference"]
    target = yumi.link_pose(q, "gripper_r_grasp")[:3, 3]
    res = yumi.inverse_kinematics({"gripper_l_grasp": target, "gripper_r_grasp": yumi.link_pose(q, "gripper_r_grasp")}, q0=q)
    assert res.position_error < 0.01
    dist, a, b = yumi.closest_pair(res.q)
    assert dist < 0
    assert {a.split("_")[1], b.split("_")[1]} == {"l", "r"} or "gripper" in a + b


def test_closest_pair_is_the_smallest_distance_and_pairs_are_read_one_by_one(yumi):
    q = yumi.configurations["reference"]
    d = yumi.collision_distances(q)
    k = int(np.argmin(d))
    dist, a, b = yumi.closest_pair(q)
    i, j = yumi.collision.pair(k)
    assert dist == d[k] and (a, b) == (yumi.link_names[yumi.collision.spheres[i].link],
                                       yumi.link_names[yumi.collision.spheres[j].link])
    pairs = yumi.collision.pairs
    assert [yumi.collision.pair(m) for m in (0, k, len(pairs) - 1)] == [pairs[0], pairs[k], pairs[-1]]
    for bad in (-1, len(pairs)):
        with pytest.raises(IndexError, match=f"pair {bad} outside"):
            yumi.collision.pair(bad)


def test_controller_order_round_trip(yumi):
    rng = np.random.default_rng(2)
    q = random_q(yumi, rng)
    abb = yumi.to_controller_order(q)
    assert abb["left"][6] == q[2] and abb["left"][2] == q[3] and abb["right"][6] == q[9]
    np.testing.assert_array_equal(yumi.from_controller_order(abb["left"], abb["right"]), q)


def test_bad_input_is_a_clear_error(yumi, tmp_path):
    with pytest.raises(ValueError, match="14 entries"):
        yumi.forward_kinematics(np.zeros(13))
    with pytest.raises(ValueError, match="NaN"):
        yumi.forward_kinematics(np.full(14, np.nan))
    with pytest.raises(KeyError, match="no link 'hand'"):
        yumi.link_pose(YUMI_HOME, "hand")
    with pytest.raises(ValueError, match=r":4: malformed XML"):
        Robot.from_urdf('<robot name="x">\n<link name="a"/>\n<link name="b">\n</robot>')
    with pytest.raises(ValueError, match="revolute joint 'j' needs <limit"):
        Robot.from_urdf('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                        '<parent link="a"/><child link="b"/></joint></robot>')
    path = tmp_path / "spheres.txt"
    path.write_text("sphere yumi_body 0 0 0 0.1\nsphere nolink 0 0 0 0.1\n")
    with pytest.raises(ValueError, match="spheres.txt:2: unknown link 'nolink'"):
        Robot.from_urdf(yumi.source, path)


def test_streamer_limits_and_mapping_agree_with_the_urdf(yumi):
    # the streamer carries its own copy of the YuMi limits (it does not depend on the model)
    from pliant import stream

    np.testing.assert_allclose(stream.YUMI_LOWER, yumi.lower_limits, atol=1e-9)
    np.testing.assert_allclose(stream.YUMI_UPPER, yumi.upper_limits, atol=1e-9)
    np.testing.assert_allclose(stream.YUMI_MAX_VELOCITY, yumi.velocity_limits, atol=1e-9)
    np.testing.assert_allclose(stream.YUMI_HOME, YUMI_HOME, atol=1e-12)
    assert tuple(stream.CHAIN_TO_ABB_AXIS) == pliant.robots.YUMI_CONTROLLER_AXES
