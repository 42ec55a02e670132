"""Kinematics edge cases through the public Robot API: bad targets, offsets and points are named
errors, and the per-q FK cache never serves a stale configuration."""

import numpy as np
import pytest

import pliant
from pliant.robots import YUMI_HOME, Robot


@pytest.fixture(scope="module")
def yumi():
    return pliant.robots.yumi()


def test_nan_ik_target_is_an_error_not_success(yumi):
    target = yumi.link_pose(YUMI_HOME, "gripper_l_grasp")
    bad = target.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValueError, match="IK target for 'gripper_l_grasp' contains NaN"):
        yumi.inverse_kinematics({"gripper_l_grasp": bad})
    with pytest.raises(ValueError, match="contains NaN"):
        yumi.inverse_kinematics({"gripper_l_grasp": np.array([0.4, np.nan, 0.3])})
    scaled = target.copy()
    scaled[:3, :3] *= 1.5
    with pytest.raises(ValueError, match="not a rigid transform"):
        yumi.inverse_kinematics({"gripper_l_grasp": scaled})
    with pytest.raises(ValueError, match=r"must be a \(3,\) position or a \(4, 4\) pose"):
        yumi.inverse_kinematics({"gripper_l_grasp": np.zeros(4)})
    with pytest.raises(KeyError, match="no link 'hand'"):
        yumi.inverse_kinematics({"hand": np.zeros(3)})
    # a reachable target still succeeds
    r = yumi.inverse_kinematics({"gripper_l_grasp": target}, q0=YUMI_HOME + 0.05)
    assert r.success and r.position_error < 1e-6


def test_frame_offsets_and_points_must_be_finite_and_rigid(yumi):
    offset = np.eye(4)
    offset[:3, 3] = (0.0, 0.0, 0.1)
    J = yumi.frame_jacobian(YUMI_HOME, "yumi_link_7_l", offset)
    assert J.shape == (6, 14) and np.all(np.isfinite(J))
    scaled = offset.copy()
    scaled[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="not a rotation"):
        yumi.frame_jacobian(YUMI_HOME, "yumi_link_7_l", scaled)
    nan_offset = offset.copy()
    nan_offset[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        yumi.frame_jacobian(YUMI_HOME, "yumi_link_7_l", nan_offset)
    with pytest.raises(ValueError, match="point contains NaN"):
        yumi.point_jacobian(YUMI_HOME, "yumi_link_7_l", (0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="points contain NaN"):
        yumi.points_jacobian(YUMI_HOME, "yumi_link_7_l", [[0.0, 0.0, np.inf]])


def test_cached_fk_follows_every_change_of_q(yumi):
    fresh = pliant.robots.yumi()
    q = YUMI_HOME.copy()
    J0 = yumi.frame_jacobian(q, "gripper_r_grasp")
    q[8] += 0.2  # in place: the same array object, other values
    J1 = yumi.frame_jacobian(q, "gripper_r_grasp")
    np.testing.assert_array_equal(J1, fresh.frame_jacobian(q.copy(), "gripper_r_grasp"))
    assert np.abs(J1 - J0).max() > 1e-3
    np.testing.assert_array_equal(yumi.forward_kinematics(q), fresh.forward_kinematics(q.copy()))
    # by index and by name agree; bad q still names the joints
    np.testing.assert_array_equal(yumi.frame_jacobian(q, yumi.link_index("gripper_r_grasp")), J1)
    with pytest.raises(ValueError, match="14 entries"):
        yumi.frame_jacobian(np.zeros(3), "gripper_r_grasp")
    with pytest.raises(ValueError, match="NaN"):
        yumi.forward_kinematics(np.full(14, np.nan))


def test_private_fk_with_another_models_data_is_an_error(yumi):
    from pliant._core import kinematics as kin

    other = Robot.from_urdf('<robot name="one"><link name="base"/><link name="a"/><joint name="j" type="continuous">'
                            '<parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint></robot>')
    data = kin.RobotData(other.model)
    with pytest.raises(ValueError, match="RobotData was made for another model"):
        kin.forward_kinematics(yumi.model, data, YUMI_HOME)


def test_urdf_edge_cases(tmp_path):
    with pytest.raises(ValueError, match="is a directory, not a URDF file"):
        Robot.from_urdf(tmp_path)
    with pytest.raises(ValueError, match="has no <link>"):
        Robot.from_urdf('<robot name="empty"></robot>')
    r = Robot.from_urdf('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
                        '<parent link="a"/><child link="b"/><limit effort="1" velocity="1"/></joint></robot>')
    assert r.lower_limits[0] == 0.0 and r.upper_limits[0] == 0.0
