"""Scene files: any elastic object a robot holds, described in YAML (:func:`pliant.scenes.load_scene`,
``pliant gui --scene FILE``, ``pliant demo --scene FILE``, a sequence's ``scene: FILE``).

Format (SI units; paths relative to the file; all keys but ``object`` and ``grips`` optional)::

    name: u_part
    robot: yumi                  # pliant's YuMi, or any URDF:
    #   robot: {urdf: robot.urdf, collision_spheres: spheres.txt}
    theta0: reference            # where the grips are recorded: a configuration of the robot
                                 # (yumi: reference, home, zero) or its joint values in degrees
    object:
      mesh: u_part.msh           # a tet mesh (.msh, .vtu, .mesh), in metres
      placement: between_grippers  # the mesh's own x axis along the line from the first grip's
                                   # link to the second's, z up, its bounding box centred between
      # or: placement: {position: [0.4, 0.0, 0.3], rotation_deg: [0, 0, 90]}  (robot base frame;
      #     rotations about x, then y, then z)
      material: {youngs_modulus: 50e3, poisson_ratio: 0.3, density: 40}
    grips:                       # what each gripper holds, in its link's frame at theta0
      left:
        link: gripper_l_grasp
        box: {center: [0, 0, 0], size: [0.03, 0.04, 0.04]}
      right:
        link: gripper_r_grasp
        sphere: {center: [0, 0, 0], radius: 0.025}
        # or nodes: [0, 1, 2]     (node indices of the mesh)
        # offset: [0, 0.002, 0]   (optional, m, link frame: the object is held that far off
        #                          where the region was recorded; what pliant calibrate fits)
    stiffness: 2000              # grip springs (N/m); default scaled with E and the object's weight
    gravity: [0, 0, -9.81]

Errors name the file and line (:class:`SceneFileError`): unknown keys, a link the robot does not
have, a grip region that selects no node (with how far the nearest node is) or a node that two
grips both hold, a theta0 outside the limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import yaml_input
from .mesh import TetMesh, load_mesh, place_mesh
from .statics import STANDARD_GRAVITY, Material


class SceneFileError(ValueError):
    """A malformed scene file: the message names the file, the line and the offending key or value."""


_err, _number, _point, _mapping, _check_keys, _file = yaml_input.raising(SceneFileError)
_py = yaml_input.value

TOP_KEYS = {"name", "robot", "theta0", "object", "grips", "stiffness", "gravity"}
ROBOT_KEYS = {"urdf", "collision_spheres"}
OBJECT_KEYS = {"mesh", "placement", "material"}
PLACEMENT_KEYS = {"position", "rotation_deg"}
MATERIAL_KEYS = {"youngs_modulus", "poisson_ratio", "density"}
GRIP_KEYS = {"link", "box", "sphere", "nodes", "offset"}


def _rotation_xyz(degrees) -> np.ndarray:
    """Rotation about x, then y, then z (fixed axes), angles in degrees."""
    rx, ry, rz = np.radians(degrees)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _robot(path, top):
    from . import robots

    if "robot" not in top:
        return robots.yumi()
    node = top["robot"][1]
    v = _py(node)
    if v == "yumi":
        return robots.yumi()
    if not isinstance(v, dict):
        _err(path, node, f"robot must be yumi or {{urdf: FILE, collision_spheres: FILE}}, got {v!r}")
    items = _mapping(path, node, "the robot")
    _check_keys(path, items, ROBOT_KEYS, "the robot")
    if "urdf" not in items:
        _err(path, node, "the robot needs urdf: FILE (or write robot: yumi)")
    urdf = _file(path, items["urdf"][1], "robot: urdf")
    spheres = _file(path, items["collision_spheres"][1], "robot: collision_spheres") if "collision_spheres" in items else None
    try:
        return robots.Robot.from_urdf(urdf, spheres)
    except ValueError as e:
        _err(path, items["urdf"][1], f"robot: {e}")


def _theta0(path, top, robot) -> np.ndarray:
    if "theta0" not in top:
        q = robot.configurations.get("reference")
        return np.asarray(q if q is not None else robot.clamp(np.zeros(robot.nq)), dtype=np.float64)
    node = top["theta0"][1]
    v = _py(node)
    if isinstance(v, str):
        if v not in robot.configurations:
            _err(path, node, f"theta0: the robot has no configuration {v!r} "
                             f"(it has: {', '.join(sorted(robot.configurations)) or 'none'})")
        q = np.asarray(robot.configurations[v], dtype=np.float64)
    else:
        if not (isinstance(v, list) and len(v) == robot.nq and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                                    and np.isfinite(c) for c in v)):
            _err(path, node, f"theta0 must be a configuration name or {robot.nq} joint values in degrees "
                             f"({', '.join(robot.joint_names)})")
        q = np.radians(np.array(v, dtype=np.float64))
    if not robot.within_limits(q):
        _err(path, node, "theta0 is outside the joint limits")
    return q


def _material(path, items) -> Material:
    if "material" not in items:
        return Material()
    node = items["material"][1]
    m = _mapping(path, node, "the material")
    _check_keys(path, m, MATERIAL_KEYS, "the material")
    d = Material()
    values = {k: _number(path, m[k][1], f"material: {k}", positive=True) if k in m else getattr(d, k)
              for k in MATERIAL_KEYS}
    try:
        return Material(**values)
    except ValueError as e:
        _err(path, node, f"material: {e}")


def _grip_specs(path, top, robot) -> list:
    if "grips" not in top:
        _err(path, None, "missing key 'grips' (what each gripper holds)")
    node = top["grips"][1]
    items = _mapping(path, node, "grips")
    if not items:
        _err(path, node, "grips is empty: name at least one grip")
    specs = []
    for name, (knode, gnode) in items.items():
        g = _mapping(path, gnode, f"grip {name!r}")
        _check_keys(path, g, GRIP_KEYS, f"grip {name!r}")
        if "link" not in g:
            _err(path, gnode, f"grip {name!r} needs link: the gripper link that holds it")
        link = _py(g["link"][1])
        if link not in robot.link_names:
            _err(path, g["link"][1], f"grip {name!r}: the robot has no link {link!r}; links: {', '.join(robot.link_names)}")
        regions = [k for k in ("box", "sphere", "nodes") if k in g]
        if len(regions) != 1:
            _err(path, gnode, f"grip {name!r} needs exactly one region: box, sphere or nodes (got "
                              f"{', '.join(regions) or 'none'})")
        kind, rnode = regions[0], g[regions[0]][1]
        if kind == "nodes":
            v = _py(rnode)
            if not (isinstance(v, list) and v and all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in v)):
                _err(path, rnode, f"grip {name!r}: nodes must be a list of node indices >= 0")
            region = np.array(v, dtype=np.int64)
        else:
            r = _mapping(path, rnode, f"grip {name!r}: {kind}")
            allowed = {"center", "size"} if kind == "box" else {"center", "radius"}
            _check_keys(path, r, allowed, f"grip {name!r}: {kind}")
            for key in allowed:
                if key not in r:
                    _err(path, rnode, f"grip {name!r}: the {kind} needs {key}")
            center = _point(path, r["center"][1], f"grip {name!r}: center")
            if kind == "box":
                size = _point(path, r["size"][1], f"grip {name!r}: size")
                if not np.all(size > 0):
                    _err(path, r["size"][1], f"grip {name!r}: the box's size must be positive along x, y and z")
                region = ("box", center, size)
            else:
                region = ("sphere", center, _number(path, r["radius"][1], f"grip {name!r}: radius", positive=True))
        offset = _point(path, g["offset"][1], f"grip {name!r}: offset") if "offset" in g else np.zeros(3)
        specs.append((name, knode, link, kind, region, offset))
    return specs


def _placed_mesh(path, items, robot, theta0, specs):
    if "mesh" not in items:
        _err(path, None, "object: missing key 'mesh' (the object's tetrahedral mesh file)")
    mesh_node = items["mesh"][1]
    try:
        local = load_mesh(_file(path, mesh_node, "object: mesh"))
    except (ValueError, OSError) as e:
        _err(path, mesh_node, f"object: mesh: {e}")
    placement = items["placement"][1] if "placement" in items else None
    v = _py(placement)
    if placement is None or v == "between_grippers":
        if len(specs) != 2:
            _err(path, placement, f"placement between_grippers needs two grips, the scene has {len(specs)}; "
                                  "give placement: {position: [...], rotation_deg: [...]}")
        poses = robot.forward_kinematics(theta0)
        a, b = (poses[robot.link_index(s[2])][:3, 3] for s in specs)
        if np.linalg.norm(b - a) < 1e-6:
            _err(path, placement, "placement between_grippers: the two grip links coincide at theta0")
        axis = (b - a) / np.linalg.norm(b - a)
        up = np.array([0.0, 0.0, 1.0]) - axis * axis[2]
        if np.linalg.norm(up) < 1e-6:  # a vertical grasp line: y up instead
            up = np.array([0.0, 1.0, 0.0]) - axis * axis[1]
        up /= np.linalg.norm(up)
        R = np.column_stack([axis, np.cross(up, axis), up])
        centre = (local.bbox_min + local.bbox_max) / 2
        return place_mesh(local, R, (a + b) / 2 - R @ centre), axis
    if not isinstance(v, dict):
        _err(path, placement, f"placement must be between_grippers or {{position, rotation_deg}}, got {v!r}")
    p = _mapping(path, placement, "the placement")
    _check_keys(path, p, PLACEMENT_KEYS, "the placement")
    position = _point(path, p["position"][1], "placement: position") if "position" in p else np.zeros(3)
    rotation = _rotation_xyz(_point(path, p["rotation_deg"][1], "placement: rotation_deg")) if "rotation_deg" in p else np.eye(3)
    return place_mesh(local, rotation, position), None


def _grip_nodes(path, specs, robot, theta0, mesh) -> list:
    """(name, link, nodes) per grip; a region that selects nothing, or a node two grips share, is an error."""
    X = mesh.rest_positions
    poses = robot.forward_kinematics(theta0)
    out, owner = [], {}
    for name, knode, link, kind, region, _ in specs:
        if kind == "nodes":
            bad = region[region >= mesh.num_nodes]
            if bad.size:
                _err(path, knode, f"grip {name!r}: node {int(bad[0])} outside the mesh's {mesh.num_nodes} nodes")
            nodes = np.unique(region)
        else:
            T = poses[robot.link_index(link)]
            local = (X - T[:3, 3]) @ T[:3, :3]  # node positions in the link's frame
            if kind == "box":
                _, center, size = region
                outside = np.maximum(np.abs(local - center) - size / 2, 0.0)
                gap = np.linalg.norm(outside, axis=1)
            else:
                _, center, radius = region
                gap = np.maximum(np.linalg.norm(local - center, axis=1) - radius, 0.0)
            nodes = np.flatnonzero(gap == 0.0)
            if nodes.size == 0:
                _err(path, knode, f"grip {name!r}: its {kind} selects no node of the object (the nearest node is "
                                  f"{gap.min() * 1e3:.1f} mm outside it, in {link}'s frame at theta0)")
        for n in nodes:
            if int(n) in owner:
                _err(path, knode, f"grips {owner[int(n)]!r} and {name!r} both hold node {int(n)}: their regions overlap")
            owner[int(n)] = name
        out.append((name, link, nodes))
    return out


@dataclass
class SceneDescription:
    """What a scene file says, checked: the placed object and the nodes each grip holds."""

    path: str
    name: str
    robot: object
    theta0: np.ndarray
    mesh: TetMesh                 #: placed in the robot's base frame at theta0 (m)
    material: Material
    grips: list                   #: (name, link, nodes) per grip
    gravity: np.ndarray
    stiffness: float | None       #: grip stiffness (N/m); None for the default
    axis: np.ndarray | None = None  #: the grasp line, for an object placed between the grippers
    info: dict = field(default_factory=dict)
    #: each grip's rigid offset (3,) in its link's frame (m), in ``grips`` order
    grip_offsets: list = field(default_factory=list)


def read_scene_file(path) -> SceneDescription:
    """Parse and check a scene file (see the module's docstring). Raises SceneFileError naming
    the file and line. :func:`pliant.scenes.load_scene` builds the solved Scene from it."""
    path = str(path)
    root, top = yaml_input.read_mapping(path, "a scene file", "the scene file", SceneFileError)
    _check_keys(path, top, TOP_KEYS, "the scene file")
    robot = _robot(path, top)
    theta0 = _theta0(path, top, robot)
    if "object" not in top:
        _err(path, root, "missing key 'object' (the mesh, its placement and material)")
    obj = _mapping(path, top["object"][1], "the object")
    _check_keys(path, obj, OBJECT_KEYS, "the object")
    material = _material(path, obj)
    specs = _grip_specs(path, top, robot)
    mesh, axis = _placed_mesh(path, obj, robot, theta0, specs)
    grips = _grip_nodes(path, specs, robot, theta0, mesh)
    gravity = _point(path, top["gravity"][1], "gravity") if "gravity" in top else np.asarray(STANDARD_GRAVITY, dtype=float)
    stiffness = _number(path, top["stiffness"][1], "stiffness", positive=True) if "stiffness" in top else None
    name = str(_py(top["name"][1])) if "name" in top else Path(path).stem
    info = {"file": path, "grips": {n: len(nodes) for n, _, nodes in grips}}
    if axis is not None:
        # placed along the grasp line: centre-line targets along it, a station every 12 mm or so
        length = float(np.ptp(mesh.rest_positions @ axis))
        info.update(length=length, stations=max(3, int(round(length / 0.012)) + 1))
    offsets = [spec[5] for spec in specs]
    return SceneDescription(path, name, robot, theta0, mesh, material, grips, gravity, stiffness, axis, info, offsets)
