"""Robots: URDF kinematics with numpy in and out, and pliant's ABB YuMi IRB 14000 model.

Configurations ``q`` are (nq,) float64 arrays in radians (metres for prismatic joints), in the
order of :attr:`Robot.joint_names`. Poses are (4, 4) homogeneous transforms in the world frame.
Jacobians are world-aligned (Pinocchio's LOCAL_WORLD_ALIGNED): columns are d/dq_k; a point
Jacobian (3, nq) is the world-frame velocity of a point fixed in a link; a frame Jacobian (6, nq)
stacks the world-frame linear velocity of the frame origin over the world-frame angular velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path

import numpy as np

from ._core import kinematics as _kin
from .data import meshes_dir

RobotModel = _kin.RobotModel
CollisionModel = _kin.CollisionModel
JointType = _kin.JointType

__all__ = [
    "Robot",
    "RobotModel",
    "CollisionModel",
    "JointType",
    "IkResult",
    "yumi",
    "YumiRobot",
    "YUMI_CONTROLLER_AXES",
    "YUMI_HOME",
    "YUMI_REFERENCE",
]

#: ABB controller axis number of each of the 7 chain positions of one YuMi arm: the joint between
#: the upper arm's two segments (chain position 3) is ABB axis 7.
YUMI_CONTROLLER_AXES = (1, 2, 7, 3, 4, 5, 6)


@dataclass
class IkResult:
    """Outcome of :meth:`Robot.inverse_kinematics`."""

    q: np.ndarray
    success: bool
    iterations: int
    position_error: float  #: largest position error over the targets (m)
    orientation_error: float  #: largest rotation angle error over the targets (rad)


class Robot:
    """A robot model with its forward-kinematics workspace and, optionally, a collision model.

    Not thread-safe (one workspace); use one Robot per thread.
    """

    def __init__(
        self,
        model: RobotModel,
        collision: CollisionModel | None = None,
        configurations: dict[str, np.ndarray] | None = None,
        source: str | None = None,
    ) -> None:
        self.model = model
        self.collision = collision
        self.configurations: dict[str, np.ndarray] = {
            k: self._check_q(v, f"configuration {k!r}") for k, v in (configurations or {}).items()
        }
        self.source = source
        self._data = _kin.RobotData(model)
        self._link_index = {name: i for i, name in enumerate(model.link_names())}
        # names and indices both map to the index: one dict lookup on the hot paths
        self._link_lookup = {**self._link_index, **{i: i for i in range(model.num_links)}}
        self._poses_shape = (model.num_links, 4, 4)
        self._jacobian_shape = (6, model.nq)
        self._link_sets: dict[tuple, np.ndarray] = {}  # Robot.kinematics: link sets resolved to indices

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, urdf: str | PathLike, collision_spheres: str | PathLike | None = None) -> "Robot":
        """Load a URDF file (a path) or URDF text (a string starting with '<'), optionally with a
        collision-sphere file. Malformed input raises ValueError naming the line or joint."""
        text = str(urdf)
        if text.lstrip().startswith("<"):
            model, source = _kin.load_urdf_string(text), None
        else:
            model, source = _kin.load_urdf_file(str(Path(urdf))), str(urdf)
        collision = None
        if collision_spheres is not None:
            collision = CollisionModel.from_file(model, str(collision_spheres))
        return cls(model, collision, source=source)

    # --- names and limits ---------------------------------------------------------------------
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def joint_names(self) -> list[str]:
        """Names of the coordinates, in the order of q."""
        return self.model.coordinate_names()

    @property
    def link_names(self) -> list[str]:
        """Link names in the order of :meth:`forward_kinematics`'s output (root first)."""
        return self.model.link_names()

    @property
    def lower_limits(self) -> np.ndarray:
        return self.model.lower_limits()

    @property
    def upper_limits(self) -> np.ndarray:
        return self.model.upper_limits()

    @property
    def velocity_limits(self) -> np.ndarray:
        return self.model.velocity_limits()

    def link_index(self, link: str | int) -> int:
        index = self._link_index.get(link) if isinstance(link, str) else None
        if index is not None:
            return index
        if isinstance(link, (int, np.integer)):
            if not 0 <= int(link) < self.model.num_links:
                raise IndexError(f"link index {link} outside [0, {self.model.num_links})")
            return int(link)
        try:
            return self._link_index[link]
        except KeyError:
            raise KeyError(f"robot {self.model.name!r} has no link {link!r}; links: {', '.join(self.link_names)}") from None

    def within_limits(self, q, tolerance: float = 0.0) -> bool:
        q = self._check_q(q)
        return bool(np.all(q >= self.lower_limits - tolerance) and np.all(q <= self.upper_limits + tolerance))

    def clamp(self, q) -> np.ndarray:
        return np.clip(self._check_q(q), self.lower_limits, self.upper_limits)

    # --- kinematics ---------------------------------------------------------------------------
    def _check_q(self, q, what: str = "q") -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (self.model.nq,):
            raise ValueError(f"{what} must have {self.model.nq} entries ({', '.join(self.model.coordinate_names())}), got {q.size}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{what} contains NaN or infinity: {q}")
        return q

    def _fk(self, q) -> None:
        self._call(_kin.update_forward_kinematics, q)

    def _call(self, kernel, q, *args):
        """``kernel(model, data, q, *args)``: FK runs in C++ only when q changed since the last
        call, so FK and several Jacobians at one q cost one FK. On bad q, the message from
        :meth:`_check_q` (it names the joints) instead of the kernel's."""
        try:
            return kernel(self.model, self._data, q, *args)
        except (ValueError, TypeError):
            q = self._check_q(q)
            return kernel(self.model, self._data, q, *args)

    def forward_kinematics(self, q) -> np.ndarray:
        """World transforms of all links at q: (n_links, 4, 4) in :attr:`link_names` order."""
        out = np.empty(self._poses_shape)
        try:
            _kin.link_poses_into(self.model, self._data, q, out)
        except (ValueError, TypeError):
            self._call(_kin.link_poses_into, q, out)
        return out

    def kinematics(self, q, links) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics and frame Jacobians in one call (one crossing into C++, for loops
        that need both at every q): the world transforms of all links (n_links, 4, 4) and the
        (k, 6, nq) Jacobians of the frames of ``links`` (names or indices), as
        :meth:`forward_kinematics` and :meth:`frame_jacobian` give them."""
        key = links if isinstance(links, tuple) else tuple(links) if isinstance(links, list) else None
        index = self._link_sets.get(key) if key is not None else None
        if index is None:  # resolved once per set of links: a loop calls this with the same ones
            if isinstance(links, (str, int, np.integer)):
                raise TypeError("links must be a sequence of link names or indices, e.g. [left, right]")
            index = np.array([self.link_index(link) for link in links], dtype=np.int64).reshape(-1)
            if key is not None and len(self._link_sets) < 64:
                self._link_sets[key] = index
        poses = np.empty(self._poses_shape)
        jacobians = np.empty((index.size, 6, self.model.nq))
        try:
            _kin.kinematics_into(self.model, self._data, q, index, poses, jacobians)
        except (ValueError, TypeError):
            self._call(_kin.kinematics_into, q, index, poses, jacobians)
        return poses, jacobians

    def link_pose(self, q, link: str | int) -> np.ndarray:
        """(4, 4) world pose of one link at q."""
        return self.forward_kinematics(q)[self.link_index(link)]

    def point_jacobian(self, q, link: str | int, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """(3, nq) Jacobian of a point given in the link frame (m)."""
        return self._call(_kin.point_jacobian_at, q, self.link_index(link), np.asarray(point, dtype=np.float64))

    def points_jacobian(self, q, link: str | int, points) -> np.ndarray:
        """(3k, nq) Jacobian of k points (k, 3) fixed in a link (link frame, m); rows 3i..3i+2 are point i."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return self._call(_kin.points_jacobian_at, q, self.link_index(link), pts)

    def frame_jacobian(self, q, link: str | int, offset=None) -> np.ndarray:
        """(6, nq) Jacobian of a frame attached to a link (``offset`` (4, 4) rigid transform in
        the link frame; a scaled, sheared or non-finite one is a ValueError)."""
        out = np.empty(self._jacobian_shape, order="F")
        index = self._link_lookup.get(link) if isinstance(link, (str, int)) else None
        if index is None:
            index = self.link_index(link)
        if offset is None:
            try:
                _kin.frame_jacobian_into(self.model, self._data, q, index, out)
            except (ValueError, TypeError):
                self._call(_kin.frame_jacobian_into, q, index, out)
        else:
            self._call(_kin.frame_jacobian_into, q, index, out, np.asarray(offset, dtype=np.float64))
        return out

    # --- collisions ---------------------------------------------------------------------------
    def _need_collision(self) -> CollisionModel:
        if self.collision is None:
            raise ValueError(f"robot {self.model.name!r} has no collision model (load one with collision_spheres=...)")
        return self.collision

    def sphere_centers(self, q) -> np.ndarray:
        """(#spheres, 3) world centres of the collision spheres at q."""
        c = self._need_collision()
        self._fk(q)
        return c.centers(self._data)

    def collision_distances(self, q) -> np.ndarray:
        """Signed distance of every checked sphere pair at q (m; negative = overlap)."""
        c = self._need_collision()
        self._fk(q)
        return c.distances(self._data)

    def collision_distance_jacobian(self, q) -> np.ndarray:
        """(#pairs, nq) Jacobian of :meth:`collision_distances`."""
        c = self._need_collision()
        self._fk(q)
        return c.distance_jacobian(self.model, self._data)

    def closest_pair(self, q) -> tuple[float, str, str]:
        """(signed distance, link a, link b) of the closest checked sphere pair at q."""
        d = self.collision_distances(q)
        k = int(np.argmin(d))
        i, j = self.collision.pair(k)
        names = self.link_names
        return float(d[k]), names[self.collision.spheres[i].link], names[self.collision.spheres[j].link]

    def is_collision_free(self, q, margin: float = 0.0) -> bool:
        return bool(np.min(self.collision_distances(q)) > margin)

    # --- inverse kinematics -------------------------------------------------------------------
    def inverse_kinematics(
        self,
        targets: dict,
        q0=None,
        orientation_weight: float = 0.3,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
    ) -> IkResult:
        """Damped least-squares IK for several link frames at once, within the joint limits.

        ``targets`` maps a link name to a (4, 4) world pose, or to a (3,) position to reach with
        the link origin only. Errors are in m (position) and rad times ``orientation_weight``
        (orientation). Returns the best configuration found and whether it met ``tolerance``.
        """
        targets = {link: _check_ik_target(link, target) for link, target in targets.items()}
        for link in targets:
            self.link_index(link)
        q = self.clamp(self.configurations.get("home", np.zeros(self.nq)) if q0 is None else q0)
        lo, hi = self.lower_limits, self.upper_limits
        damping = 1e-3
        best = None
        for it in range(max_iterations + 1):
            poses = self.forward_kinematics(q)
            rows, jac = [], []
            pos_err = rot_err = 0.0
            for link, target in targets.items():
                idx = self.link_index(link)
                T = poses[idx]
                J = self.frame_jacobian(q, idx)
                if target.shape == (3,):
                    e = target - T[:3, 3]
                    rows.append(e)
                    jac.append(J[:3])
                    pos_err = max(pos_err, np.linalg.norm(e))
                else:
                    e_p = target[:3, 3] - T[:3, 3]
                    R_err = target[:3, :3] @ T[:3, :3].T
                    e_r = _rotation_log(R_err)
                    rows.append(np.concatenate([e_p, orientation_weight * e_r]))
                    jac.append(np.vstack([J[:3], orientation_weight * J[3:]]))
                    pos_err = max(pos_err, np.linalg.norm(e_p))
                    rot_err = max(rot_err, np.linalg.norm(e_r))
            e = np.concatenate(rows)
            Jm = np.vstack(jac)
            err = float(np.linalg.norm(e))
            if best is None or err < best[0]:
                best = (err, q.copy(), it, pos_err, rot_err)
            if pos_err < tolerance and rot_err < tolerance / max(orientation_weight, 1e-12):
                break
            if it == max_iterations:
                break
            step = Jm.T @ np.linalg.solve(Jm @ Jm.T + damping**2 * np.eye(len(e)), e)
            q = np.clip(q + step, lo, hi)
        err, q_best, it, pos_err, rot_err = best
        ok = pos_err < tolerance and rot_err < tolerance / max(orientation_weight, 1e-12)
        return IkResult(q=q_best, success=bool(ok), iterations=it, position_error=pos_err, orientation_error=rot_err)

    def __repr__(self) -> str:
        spheres = f", {self.collision.num_spheres} collision spheres" if self.collision is not None else ""
        return f"Robot({self.model.name!r}, {self.nq} joints, {self.model.num_links} links{spheres})"


def _check_ik_target(link, target) -> np.ndarray:
    """An IK target as a finite (3,) position or a (4, 4) rigid pose, else a ValueError naming the link
    (a NaN target would otherwise compare as met: ``max(0.0, nan)`` is 0.0)."""
    t = np.asarray(target, dtype=np.float64)
    if t.shape not in ((3,), (4, 4)):
        raise ValueError(f"IK target for {link!r} must be a (3,) position or a (4, 4) pose, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"IK target for {link!r} contains NaN or infinity: {t.tolist()}")
    if t.shape == (4, 4):
        R = t[:3, :3]
        if not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) \
                or np.linalg.det(R) < 0.0:
            raise ValueError(f"IK target for {link!r} is not a rigid transform (rotation block not orthonormal "
                             "with det +1, or last row not (0, 0, 0, 1))")
    return t


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (rad)."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return 0.5 * w
    if np.pi - angle < 1e-6:
        # near pi: axis from the symmetric part
        M = (R + np.eye(3)) / 2.0
        axis = M[:, int(np.argmax(np.diag(M)))]
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * w


#: The ABB synchronisation ("home") pose, chain order (deg): left [0, -130, 135, 30, 0, 40, 0],
#: right the mirror image with axis 7 at -135.
YUMI_HOME = np.deg2rad([0.0, -130.0, 135.0, 30.0, 0.0, 40.0, 0.0, 0.0, -130.0, -135.0, 30.0, 0.0, 40.0, 0.0])

#: The reference pose for holding a bar: both grasp frames 0.45 m in front of the body's
#: vertical axis and 0.35 m above the table, 0.30 m apart (left at y = +0.15, right at
#: y = -0.15), approach axes facing each other (left z = -y, right z = +y), fingers closing
#: vertically (grasp x = world +z). Found by inverse kinematics (meshes/yumi/README.md);
#: mirror-symmetric (pitch joints equal, roll joints negated) up to the 0.23 degree mount
#: asymmetry, every joint at least 63 degrees from its limits.
YUMI_REFERENCE = np.array([
    -0.9764292062, -1.0025941294, 1.3272908522, 0.1133554977, -0.1879110610, 1.2962576210, -0.7849486331,
    0.9726379474, -1.0027308799, -1.3272336820, 0.1133600007, 0.1875818706, 1.2961482679, 0.7852218621,
])


class YumiRobot(Robot):
    """pliant's ABB YuMi IRB 14000 model: 14 joints ordered [left 1..7, right 1..7] in kinematic
    chain order, i.e. per arm ``yumi_joint_1, _2, _7, _3, _4, _5, _6`` (the joint named 7 is the
    third in the chain; names follow the ABB axis numbers)."""

    ARMS = ("left", "right")
    #: the grasp frames: the point midway between the fingertip pads of each gripper
    GRASP_LINKS = {"left": "gripper_l_grasp", "right": "gripper_r_grasp"}

    @property
    def controller_axes(self) -> list[tuple[str, int]]:
        """(arm, ABB axis number) of each entry of q: chain position 3 of each arm is axis 7."""
        return [(arm, axis) for arm in self.ARMS for axis in YUMI_CONTROLLER_AXES]

    def arm_slice(self, arm: str) -> slice:
        if arm not in self.ARMS:
            raise ValueError(f"arm must be 'left' or 'right', got {arm!r}")
        return slice(0, 7) if arm == "left" else slice(7, 14)

    def to_controller_order(self, q) -> dict[str, np.ndarray]:
        """Per arm, the joint values in ABB axis order [1, 2, 3, 4, 5, 6, 7] (same units as q).
        On the EGM wire axes 1-6 go in ``joints`` and axis 7 in ``externalJoints[0]``."""
        q = self._check_q(q)
        out = {}
        for arm in self.ARMS:
            chain = q[self.arm_slice(arm)]
            abb = np.empty(7)
            for pos, axis in enumerate(YUMI_CONTROLLER_AXES):
                abb[axis - 1] = chain[pos]
            out[arm] = abb
        return out

    def from_controller_order(self, left, right) -> np.ndarray:
        """Inverse of :meth:`to_controller_order`: two arrays in ABB axis order to q."""
        q = np.empty(14)
        for arm, abb in (("left", left), ("right", right)):
            abb = np.asarray(abb, dtype=np.float64).reshape(-1)
            if abb.shape != (7,):
                raise ValueError(f"{arm}: need 7 axis values in ABB order, got {abb.size}")
            base = 0 if arm == "left" else 7
            for pos, axis in enumerate(YUMI_CONTROLLER_AXES):
                q[base + pos] = abb[axis - 1]
        return q


def yumi() -> YumiRobot:
    """pliant's YuMi IRB 14000 (``meshes/yumi/``): URDF kinematics, collision spheres, and the
    named configurations ``home`` and ``reference`` (holding a bar in front of the body)."""
    folder = meshes_dir() / "yumi"
    model = _kin.load_urdf_file(str(folder / "yumi.urdf"))
    collision = CollisionModel.from_file(model, str(folder / "yumi_collision_spheres.txt"))
    return YumiRobot(model, collision, {"home": YUMI_HOME, "reference": YUMI_REFERENCE}, source=str(folder / "yumi.urdf"))
