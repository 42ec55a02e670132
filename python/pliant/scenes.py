"""Scenes: a robot holding an elastic object. ``yumi_bar()`` is pliant's default scene.

The object's rest mesh is placed in the world so that, at the reference configuration theta0,
the gripped regions sit in the grippers; the grip springs then keep them there as theta moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import control, export, robots
from .data import mesh_path
from .mesh import (DEFAULT_BAR_FILE, DEFAULT_FRAME_FILE, TetMesh, default_bar, load_mesh, make_square_frame,
                   place_mesh)
from .statics import (ElasticBody, Material, StaticsOptions, STANDARD_GRAVITY, object_weight,
                      weight_floor_stiffness)

__all__ = ["Scene", "ValidationReport", "yumi_bar", "yumi_frame", "robot_bar", "place_mesh", "grip_stiffness",
           "anchored_bar", "s_curve", "S_AMPLITUDE"]

#: Amplitude (m) of the paper's Fig. 5 S-shaped centre-line target.
S_AMPLITUDE = 0.025


def s_curve(centre: control.CenterlineTarget, lift: float = 0.0, amplitude: float = S_AMPLITUDE) -> np.ndarray:
    """The Fig. 5 target, (100, 3) points (m): the bar's rest centre line plus a vertical S of
    ``amplitude`` (m), all of it raised by ``lift`` (m)."""
    rest = centre.rest_centers
    s = np.linspace(0.0, 1.0, 100)
    curve = rest[0] + np.outer(s, rest[-1] - rest[0])
    curve[:, 2] += amplitude * np.sin(2 * np.pi * s) + lift
    return curve


def anchored_bar(mesh: TetMesh | None = None, hold_length: float = 0.02) -> ElasticBody:
    """The bar alone (default: the shipped 1458-tet bar, along its local x) held by anchor springs
    over the last ``hold_length`` (m) of each end, as the grippers hold it: the statics scene
    without a robot."""
    mesh = default_bar() if mesh is None else mesh
    body = ElasticBody(mesh)
    lo, hi = mesh.bbox_min[0], mesh.bbox_max[0]
    if not hi - lo > 2 * hold_length:
        raise ValueError(f"the bar is {(hi - lo) * 1e3:.1f} mm long: too short to hold "
                         f"{hold_length * 1e3:.1f} mm of each end with free length between them")
    ends = body.nodes_where(lambda X: (X[:, 0] <= lo + hold_length + 1e-9) | (X[:, 0] >= hi - hold_length - 1e-9))
    body.anchor(ends)
    return body


def grip_stiffness(mesh: TetMesh, material, gravity=STANDARD_GRAVITY, gripped_nodes: int | None = None) -> float:
    """K = max(30 E h, W / (n * 1 um)) (N/m), h the mean edge length, W the object's weight, n the
    gripped nodes (default: all nodes, the weakest floor). 30 E h keeps a gripped node within 2 um
    of its gripper under the bar's weight and within 0.04 mm while the bar is bent into a strong S
    (Fig. 5), while Newton's matrix stays well conditioned (a node's own stiffness is about E h);
    the weight floor holds the grips of a very soft object (E of a few Pa) just as tightly.
    ``material`` is one Material, or a list of one per region (E: the stiffest region's)."""
    stiffest = max(m.youngs_modulus for m in material) if isinstance(material, (list, tuple)) else material.youngs_modulus
    return max(30.0 * stiffest * mesh.mean_edge_length,
               weight_floor_stiffness(mesh, material, gravity, gripped_nodes))


@dataclass
class ValidationReport:
    """What a solved scene looks like physically (SI units)."""

    residual_force: float          #: largest net nodal force (N)
    weight: float                  #: the object's weight (N), the scale of residual_force
    max_grip_distance: float       #: largest distance of a gripped node from its gripper point (m)
    mean_grip_distance: float
    min_joint_limit_margin: float  #: smallest distance of a joint to a limit (rad; < 0 outside)
    joint_limit_margins: np.ndarray
    min_collision_distance: float  #: smallest signed sphere-pair distance (m; < 0 overlapping)
    closest_links: tuple
    min_volume_ratio: float        #: smallest element J (> 0: nothing inverted)
    statics_status: str
    #: smallest signed distance of an object surface node from a robot sphere (m; < 0 inside one),
    #: grips left out (see :meth:`Scene.clearance_barrier`); inf without a collision model
    object_clearance: float = float("inf")
    object_clearance_link: str = ""    #: the link of that sphere

    @property
    def ok(self) -> bool:
        """Equilibrium within 1e-6 of the weight, grips within 0.1 mm, limits, self-collision and
        object-robot clearance respected."""
        return not self.failures

    @property
    def failures(self) -> list[str]:
        """What fails the check, one phrase each (empty when ok)."""
        out = []
        if not self.residual_force <= 1e-6 * self.weight:
            out.append(f"residual force {self.residual_force:.2e} N above 1e-6 of the weight")
        if not self.max_grip_distance < 1e-4:
            out.append(f"a gripped node {self.max_grip_distance * 1e3:.3f} mm from its gripper (0.1 mm allowed)")
        if not self.min_joint_limit_margin >= 0:
            out.append(f"a joint {np.degrees(-self.min_joint_limit_margin):.2f} deg past its limit")
        if not self.min_collision_distance > 0:
            out.append(f"{self.closest_links[0]} and {self.closest_links[1]} overlap by "
                       f"{-self.min_collision_distance * 1e3:.2f} mm")
        if not self.min_volume_ratio > 0:
            out.append("an element inverted")
        if not self.object_clearance > 0:
            out.append(f"the object {-self.object_clearance * 1e3:.2f} mm inside {self.object_clearance_link}")
        return out

    def __str__(self) -> str:
        return (f"residual force {self.residual_force:.2e} N ({self.residual_force / self.weight:.1e} of the weight), "
                f"grip distance max {self.max_grip_distance * 1e3:.4f} mm, joint-limit margin "
                f"{np.degrees(self.min_joint_limit_margin):.1f} deg, collision clearance "
                f"{self.min_collision_distance * 1e3:.1f} mm ({self.closest_links[0]} / {self.closest_links[1]}), "
                f"object clearance {self.object_clearance * 1e3:.1f} mm ({self.object_clearance_link or '-'}), min J {self.min_volume_ratio:.3f}, statics {self.statics_status}")


@dataclass
class Scene:
    """Robot + elastic object + grips + theta0, with the C++ ShapeScene that solves it."""

    robot: robots.Robot
    mesh: TetMesh
    material: Material  #: the first region's material (the only one of an object of one material)
    gravity: np.ndarray
    core: control.ShapeScene
    name: str = "scene"
    axis: np.ndarray | None = None  #: world rest axis of a bar (for centre-line targets)
    info: dict = field(default_factory=dict)
    _surface: tuple | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def theta0(self) -> np.ndarray:
        return self.core.theta0

    @property
    def theta(self) -> np.ndarray:
        return self.core.theta

    @property
    def materials(self) -> list:
        """One material per region of the mesh, in ``mesh.region_names`` order (one for an object of one material)."""
        return list(self.core.materials)

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) current equilibrium (m)."""
        return self.core.positions

    def solve(self, theta=None):
        """Statics at theta (default: theta0). Returns the StaticsSummary; a failure keeps the
        previous state and is reported in the summary."""
        theta = self.theta0 if theta is None else np.asarray(theta, dtype=np.float64)
        return self.core.solve(theta)

    def sensitivity(self) -> np.ndarray:
        """dx/dtheta (3n, nq) at the current state."""
        return self.core.sensitivity()

    def set_parameters(self, parameters: control.SceneParameters):
        """Change the model parameters (material, grip stiffness, grip offsets) and re-solve at the
        current theta; returns the StaticsSummary (a failure keeps the previous parameters and
        state). :attr:`material` and :attr:`materials` follow."""
        summary = self.core.set_parameters(parameters)
        self.material = self.core.materials[0]
        return summary

    # --- objectives ---------------------------------------------------------------------------
    def node_targets(self, nodes, targets, weight: float = 1.0) -> control.NodeTargets:
        return control.NodeTargets(self.mesh.num_nodes, np.asarray(nodes, dtype=np.int64).reshape(-1),
                                   np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 3), weight)

    def centerline_target(self, num_stations: int | None = None, weight: float = 1.0) -> control.CenterlineTarget:
        if self.axis is None:
            raise ValueError(f"scene {self.name!r} has no bar axis; centre-line targets are for bars and ropes")
        n = num_stations if num_stations is not None else self.info.get("stations", 28)
        return control.CenterlineTarget(self.mesh, self.axis, int(n), weight)

    def joint_limit_barrier(self, barrier: control.Barrier | None = None) -> control.JointLimitBarrier:
        b = control.JointLimitBarrier.default_barrier() if barrier is None else barrier
        return control.JointLimitBarrier(self.robot.lower_limits, self.robot.upper_limits, b)

    def collision_barrier(self, barrier: control.Barrier | None = None) -> control.CollisionBarrier:
        if self.robot.collision is None:
            raise ValueError("the robot has no collision model")
        b = control.CollisionBarrier.default_barrier() if barrier is None else barrier
        return control.CollisionBarrier(self.robot.model, self.robot.collision, b)

    def clearance_barrier(self, barrier: control.Barrier | None = None) -> control.ClearanceBarrier:
        """A barrier keeping the object's surface nodes out of the robot's collision spheres. Not
        checked: the gripped nodes, and the spheres of the rigid bodies holding a grip (gripper,
        fingers, flange), which hold the object by design."""
        if self.robot.collision is None:
            raise ValueError("the robot has no collision model")
        b = control.ClearanceBarrier.default_barrier() if barrier is None else barrier
        nodes = np.setdiff1d(self._surface_nodes(), np.asarray(self.core.grip_nodes)).astype(np.int64)
        grip_links = list(self.core.grip_links())
        return control.ClearanceBarrier(self.robot.model, self.robot.collision, nodes, self.mesh.num_nodes,
                                        grip_links, b)

    def _surface_nodes(self) -> np.ndarray:
        # the mesh's boundary nodes, found once per mesh (validate asks at every check)
        if self._surface is None or self._surface[0] is not self.mesh:
            nodes = np.unique(np.asarray(self.mesh.boundary_faces()).reshape(-1))
            nodes.setflags(write=False)  # shared by every caller
            self._surface = (self.mesh, nodes)
        return self._surface[1]

    def stability_barrier(self, threshold: float, stiffness: float | None = None) -> control.StabilityBarrier:
        """A barrier keeping the stability margin (softest-mode eigenvalue, 1/s^2) above
        ``threshold``: the object is kept from getting close to buckling. ``stiffness`` defaults
        to 1e-3 / threshold^2, so a margin at half the threshold costs about as much as a target
        missed by a centimetre."""
        k = 1e-3 / threshold**2 if stiffness is None else float(stiffness)
        return control.StabilityBarrier(self.core, float(threshold), k)

    def objective(self, *terms, joint_limits: bool = True, collisions: bool = True,
                  clearance: bool = True) -> control.Objective:
        """An Objective of the given terms plus (by default) the joint-limit, self-collision and
        object-robot clearance barriers."""
        o = control.Objective()
        for t in terms:
            o.add_term(t)
        if joint_limits:
            o.add_term(self.joint_limit_barrier())
        if collisions and self.robot.collision is not None:
            o.add_term(self.collision_barrier())
        if clearance and self.robot.collision is not None:
            o.add_term(self.clearance_barrier())
        return o

    def nearest_node(self, point) -> int:
        """Index of the node nearest to a world point at the current state."""
        d = np.linalg.norm(self.positions - np.asarray(point, dtype=np.float64), axis=1)
        return int(np.argmin(d))

    def validate(self) -> "ValidationReport":
        """Physics check of the current state: residual force, gripper-to-node distances, joint-limit
        and collision margins (see :class:`ValidationReport`)."""
        core = self.core
        x = self.positions
        forces = -core.problem.gradient(x)
        gripped = np.asarray(core.grip_nodes)
        grip_gap = np.linalg.norm(x[gripped] - np.asarray(core.grip_targets), axis=1)
        theta = core.theta
        limit_margin = np.minimum(theta - self.robot.lower_limits, self.robot.upper_limits - theta)
        clearance, clearance_link = float("inf"), ""
        if self.robot.collision is not None:
            d, a, b = self.robot.closest_pair(theta)
            dist, _, link = self.clearance_barrier().clearance(np.ascontiguousarray(x).reshape(-1), theta)
            if link >= 0:
                clearance, clearance_link = float(dist), self.robot.link_names[link]
        else:
            d, a, b = float("inf"), "", ""
        weight = object_weight(self.mesh, self.materials, self.gravity)
        return ValidationReport(
            residual_force=float(np.max(np.linalg.norm(forces, axis=1))),
            weight=weight,
            max_grip_distance=float(np.max(grip_gap)),
            mean_grip_distance=float(np.mean(grip_gap)),
            min_joint_limit_margin=float(np.min(limit_margin)),
            joint_limit_margins=limit_margin,
            min_collision_distance=float(d),
            closest_links=(a, b),
            min_volume_ratio=float(np.min(core.volume_ratios())),
            statics_status=core.last_summary.status.name if core.solved else "NOT_SOLVED",
            object_clearance=clearance,
            object_clearance_link=clearance_link,
        )

    def export(self, path, objective: control.Objective | None = None, **extra) -> None:
        """Write the current state (.npz with the statics keys plus theta, joint_names, target_nodes,
        target_positions; or .vtu), grips written as anchors (see :mod:`pliant.export`)."""
        export.export_scene(path, self, objective, **extra)


def _bar_scene(robot, mesh_local, material, gravity, grip_length, stiffness, options, name,
               grasp_links=None, theta0=None) -> Scene:
    """Place a bar mesh (along its local x, centred) between the two grasp frames at theta0."""
    theta0 = robot.configurations["reference"] if theta0 is None else theta0
    grasp = robot.GRASP_LINKS if grasp_links is None else grasp_links
    poses = robot.forward_kinematics(theta0)
    pl = poses[robot.link_index(grasp["left"])][:3, 3]
    pr = poses[robot.link_index(grasp["right"])][:3, 3]
    if np.linalg.norm(pr - pl) < 1e-6:
        raise ValueError(f"{name}: the two grasp frames coincide at theta0; the bar needs two grippers apart")
    axis = (pr - pl) / np.linalg.norm(pr - pl)
    lo, hi = mesh_local.bbox_min[0], mesh_local.bbox_max[0]
    length = hi - lo
    # local x -> from the left to the right grasp point, local z -> as close to world up as possible
    up = np.array([0.0, 0.0, 1.0]) - axis * axis[2]
    up /= np.linalg.norm(up)
    R = np.column_stack([axis, np.cross(up, axis), up])
    centre_local = np.array([(lo + hi) / 2, 0.0, 0.0])
    translation = (pl + pr) / 2 - R @ centre_local
    mesh = place_mesh(mesh_local, R, translation)
    s = (mesh.rest_positions - (pl + pr) / 2) @ axis  # rest coordinate along the bar
    left_nodes = np.flatnonzero(s <= -length / 2 + grip_length + 1e-9)
    right_nodes = np.flatnonzero(s >= length / 2 - grip_length - 1e-9)
    if not length > 2 * grip_length:
        raise ValueError(f"the bar is {length * 1e3:.1f} mm long: too short for two grips of "
                         f"grip_length {grip_length * 1e3:.1f} mm with free length between them")
    K = grip_stiffness(mesh, material, gravity, len(left_nodes) + len(right_nodes)) if stiffness is None else float(stiffness)
    core = control.ShapeScene(robot.model, mesh, material, np.asarray(gravity, dtype=np.float64), K, theta0,
                              options if options is not None else StaticsOptions())
    core.add_grip("left", robot.link_index(grasp["left"]), left_nodes)
    core.add_grip("right", robot.link_index(grasp["right"]), right_nodes)
    layers = len(np.unique(np.round(mesh_local.rest_positions[:, 0], 9)))
    scene = Scene(robot, mesh, material, np.asarray(gravity, dtype=np.float64), core, name, axis,
                  {"stations": layers, "grip_length": grip_length, "length": length,
                   "placement": (R, translation)})
    summary = core.solve_reference()
    if not summary.converged:
        raise RuntimeError(f"{name}: statics at theta0 failed: {summary.brief_report()}")
    return scene


def yumi_bar(mesh: TetMesh | str | None = None, material: Material | None = None, gravity=STANDARD_GRAVITY,
             grip_length: float = 0.02, stiffness: float | None = None,
             statics: StaticsOptions | None = None) -> Scene:
    """pliant's default scene: YuMi in its reference pose holding the 320 mm foam bar between its
    grippers, each gripper holding the last ``grip_length`` (2 cm) of its end. ``mesh`` is any bar
    mesh along its local x (a TetMesh or a file), default the shipped 1458-tet bar."""
    robot = robots.yumi()
    m = default_bar() if mesh is None else (load_mesh(mesh) if isinstance(mesh, str) else mesh)
    scene = _bar_scene(robot, m, material if material is not None else Material(), gravity, grip_length, stiffness,
                       statics, "yumi_bar")
    if mesh is None or isinstance(mesh, str):
        scene.info["mesh_file"] = str(mesh_path(DEFAULT_BAR_FILE) if mesh is None else mesh)
    return scene


def robot_bar(robot: robots.Robot, grasp_links, theta0=None, mesh: TetMesh | str | None = None,
              material: Material | None = None, gravity=STANDARD_GRAVITY, grip_length: float = 0.02,
              stiffness: float | None = None, statics: StaticsOptions | None = None,
              name: str = "robot_bar") -> Scene:
    """A bar held between two links of any robot (e.g. loaded with ``Robot.from_urdf``):
    ``grasp_links`` names the (left, right) grasp links (a pair or {"left", "right"}), theta0
    (default: the robot's "reference" configuration, else zeros clamped into the limits) is
    where the grips are recorded; the bar (default: the shipped one) is placed between them."""
    if isinstance(grasp_links, dict):
        grasp = {"left": grasp_links["left"], "right": grasp_links["right"]}
    else:
        left, right = grasp_links
        grasp = {"left": left, "right": right}
    for side, link in grasp.items():
        if link not in robot.link_names:
            raise ValueError(f"{name}: the {side} grasp link {link!r} is not a link of the robot; links: "
                             f"{', '.join(robot.link_names)}")
    if theta0 is None:
        theta0 = robot.configurations.get("reference", robot.clamp(np.zeros(robot.nq)))
    theta0 = robot._check_q(theta0, "theta0")
    if not robot.within_limits(theta0):
        raise ValueError(f"{name}: theta0 is outside the joint limits")
    m = default_bar() if mesh is None else (load_mesh(mesh) if isinstance(mesh, str) else mesh)
    return _bar_scene(robot, m, material if material is not None else Material(), gravity, grip_length, stiffness,
                      statics, name, grasp, theta0)


def yumi_frame(material: Material | None = None, gravity=STANDARD_GRAVITY, stiffness: float | None = None,
               statics: StaticsOptions | None = None) -> Scene:
    """YuMi holding the shipped square frame (330 mm, 30 mm bars) horizontally by the middle of
    two opposite bars, 2 cm of each bar in each gripper (the setting of the paper's Fig. 4)."""
    from .mesh import default_frame

    robot = robots.yumi()
    frame = default_frame()
    mat = material if material is not None else Material()
    theta0 = robot.configurations["reference"]
    poses = robot.forward_kinematics(theta0)
    pl = poses[robot.link_index(robot.GRASP_LINKS["left"])][:3, 3]
    pr = poses[robot.link_index(robot.GRASP_LINKS["right"])][:3, 3]
    axis = (pr - pl) / np.linalg.norm(pr - pl)
    # frame local y -> the grasp line (left at +y), local z -> up
    up = np.array([0.0, 0.0, 1.0]) - axis * axis[2]
    up /= np.linalg.norm(up)
    R = np.column_stack([np.cross(-axis, up), -axis, up])
    mesh = place_mesh(frame, R, (pl + pr) / 2)
    half = frame.bbox_max[1]  # outer half-size
    width = 0.03
    local = frame.rest_positions
    near_x = np.abs(local[:, 0]) <= 0.01 + 1e-9
    left_nodes = np.flatnonzero(near_x & (local[:, 1] >= half - width - 1e-9))
    right_nodes = np.flatnonzero(near_x & (local[:, 1] <= -half + width + 1e-9))
    K = grip_stiffness(mesh, mat, gravity, len(left_nodes) + len(right_nodes)) if stiffness is None else float(stiffness)
    core = control.ShapeScene(robot.model, mesh, mat, np.asarray(gravity, dtype=np.float64), K, theta0,
                              statics if statics is not None else StaticsOptions())
    core.add_grip("left", robot.link_index(robot.GRASP_LINKS["left"]), left_nodes)
    core.add_grip("right", robot.link_index(robot.GRASP_LINKS["right"]), right_nodes)
    scene = Scene(robot, mesh, mat, np.asarray(gravity, dtype=np.float64), core, "yumi_frame", None,
                  {"mesh_file": str(mesh_path(DEFAULT_FRAME_FILE)), "placement": (R, (pl + pr) / 2)})
    summary = core.solve_reference()
    if not summary.converged:
        raise RuntimeError(f"yumi_frame: statics at theta0 failed: {summary.brief_report()}")
    return scene


def load_scene(path, statics: StaticsOptions | None = None, material: Material | None = None) -> Scene:
    """The scene a scene file describes (any object, any robot; format in :mod:`pliant.scene_file`),
    solved at its theta0; ``material`` replaces the file's (every region's; or a list, one per
    region of the mesh). Raises SceneFileError (a ValueError
    naming the file and line) for a bad file, RuntimeError when statics at theta0 fails."""
    import dataclasses

    from .scene_file import read_scene_file

    d = read_scene_file(path)
    if isinstance(material, (list, tuple)):
        d = dataclasses.replace(d, material=material[0], materials=list(material))
    elif material is not None:
        d = dataclasses.replace(d, material=material, materials=None)
    held = sum(len(nodes) for _, _, nodes in d.grips)
    materials = d.materials if d.materials is not None else d.material
    K = d.stiffness if d.stiffness is not None else grip_stiffness(d.mesh, materials, d.gravity, held)
    core = control.ShapeScene(d.robot.model, d.mesh, materials, d.gravity, K, d.theta0,
                              statics if statics is not None else StaticsOptions())
    for name, link, nodes in d.grips:
        core.add_grip(name, d.robot.link_index(link), nodes)
    scene = Scene(d.robot, d.mesh, core.materials[0], d.gravity, core, d.name, d.axis, d.info)
    parameters = core.parameters
    parameters.grip_offsets = [np.asarray(o, dtype=np.float64) for o in d.grip_offsets]
    summary = core.set_parameters(parameters)  # an unsolved scene: set, then solved at theta0
    if not summary.converged:
        raise RuntimeError(f"{d.path}: statics at theta0 failed: {summary.brief_report()} (do the grips hold it?)")
    return scene
