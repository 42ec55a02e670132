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
      # regions:                 # an object of several materials: one per region of the mesh (Gmsh
      #   insert: {youngs_modulus: 150e3}  # physical volumes by name or tag, Medit references, or an
      #                          # integer cell array 'region'); keys left out, and regions not
      #                          # listed, take `material`'s values. Fit them as E_insert, ...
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

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import yaml_input
from .mesh import TetMesh, load_mesh, place_mesh
from .statics import MATERIAL_PARAMETERS, STANDARD_GRAVITY, Material


class SceneFileError(ValueError):
    """A malformed scene file: the message names the file, the line and the offending key or value."""


_err, _number, _point, _mapping, _check_keys, _file = yaml_input.raising(SceneFileError)
_py = yaml_input.value

TOP_KEYS = {"name", "robot", "theta0", "object", "grips", "stiffness", "gravity"}
ROBOT_KEYS = {"urdf", "collision_spheres"}
OBJECT_KEYS = {"mesh", "placement", "material", "regions"}
PLACEMENT_KEYS = {"position", "rotation_deg"}
MATERIAL_KEYS = set(MATERIAL_PARAMETERS)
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


def _material(path, items, key="material", base: Material | None = None) -> Material:
    if key not in items:
        return Material() if base is None else base
    node = items[key][1]
    m = _mapping(path, node, f"the {key}")
    _check_keys(path, m, MATERIAL_KEYS, f"the {key}")
    d = Material() if base is None else base
    values = {k: _number(path, m[k][1], f"{key}: {k}", positive=True) if k in m else getattr(d, k)
              for k in MATERIAL_KEYS}
    try:
        return Material(**values)
    except ValueError as e:
        _err(path, node, f"{key}: {e}")


def _region_materials(path, items, mesh, material) -> list | None:
    """One material per region of the mesh: `material`, with each listed region's values over it."""
    if "regions" not in items:
        return None
    node = items["regions"][1]
    listed = _mapping(path, node, "regions")
    names = list(mesh.region_names)
    materials = [material] * len(names)
    for key, (knode, _) in listed.items():
        if str(key) not in names:
            _err(path, knode, f"regions: the mesh has no region {key!r} (it has: {', '.join(names)})")
        materials[names.index(str(key))] = _material(path, listed, key, base=material)
    return materials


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
        local = load_mesh(_file(path, mesh_node, "object: mesh"), regions="regions" in items)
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


def region_gaps(points, link_pose, region) -> np.ndarray:
    """Distance (m) of each point ((n, 3), base frame) outside a grip region given in a link's
    frame (``link_pose``, 4 x 4): ``("box", center, size)`` or ``("sphere", center, radius)``;
    0 inside."""
    local = (np.asarray(points) - link_pose[:3, 3]) @ link_pose[:3, :3]  # in the link's frame
    if region[0] == "box":
        _, center, size = region
        return np.linalg.norm(np.maximum(np.abs(local - center) - np.asarray(size) / 2, 0.0), axis=1)
    _, center, radius = region
    return np.maximum(np.linalg.norm(local - center, axis=1) - radius, 0.0)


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
            gap = region_gaps(X, poses[robot.link_index(link)], region)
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
    material: Material            #: the object's material (with regions: the one regions not listed take)
    grips: list                   #: (name, link, nodes) per grip
    gravity: np.ndarray
    stiffness: float | None       #: grip stiffness (N/m); None for the default
    axis: np.ndarray | None = None  #: the grasp line, for an object placed between the grippers
    info: dict = field(default_factory=dict)
    #: each grip's rigid offset (3,) in its link's frame (m), in ``grips`` order
    grip_offsets: list = field(default_factory=list)
    #: with ``regions:``, one material per region of the mesh (``mesh.region_names`` order); else None
    materials: list | None = None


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
    materials = _region_materials(path, obj, mesh, material)
    gravity = _point(path, top["gravity"][1], "gravity") if "gravity" in top else np.asarray(STANDARD_GRAVITY, dtype=float)
    stiffness = _number(path, top["stiffness"][1], "stiffness", positive=True) if "stiffness" in top else None
    name = str(_py(top["name"][1])) if "name" in top else Path(path).stem
    info = {"file": path, "grips": {n: len(nodes) for n, _, nodes in grips}}
    if axis is not None:
        # placed along the grasp line: centre-line targets along it, a station every 12 mm or so
        length = float(np.ptp(mesh.rest_positions @ axis))
        info.update(length=length, stations=max(3, int(round(length / 0.012)) + 1))
    offsets = [spec[5] for spec in specs]
    return SceneDescription(path, name, robot, theta0, mesh, material, grips, gravity, stiffness, axis, info, offsets,
                            materials)


# --- writing ------------------------------------------------------------------------------

def _rotation_deg(R: np.ndarray) -> list:
    """Angles (deg) about x, then y, then z (fixed axes) with R = Rz Ry Rx: the scene file's rotation_deg."""
    ry = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    rx = math.atan2(R[2, 1], R[2, 2])
    rz = math.atan2(R[1, 0], R[0, 0])
    return [math.degrees(a) for a in (rx, ry, rz)]


def _relative(path, to_folder) -> str:
    try:
        return os.path.relpath(os.path.abspath(path), os.path.abspath(to_folder))
    except ValueError:  # another drive
        return os.path.abspath(path)


def _material_dict(m) -> dict:
    return {"youngs_modulus": float(m.youngs_modulus), "poisson_ratio": float(m.poisson_ratio),
            "density": float(m.density)}


def scene_document(scene, out_path, parameters=None, grips: dict | None = None, name: str | None = None) -> dict:
    """The scene file (as a dict, to be written at ``out_path``) of a :class:`pliant.scenes.Scene`:
    for a scene read from a file, that file (paths made relative to ``out_path``'s folder); for
    the shipped bar and frame, a scene file that builds them. The material, stiffness and grip
    offsets are ``parameters`` (default: the scene's); ``grips`` (name -> region, e.g.
    ``{"box": {"center": [...], "size": [...]}}`` in the grip link's frame) replaces the regions
    of the grips it names."""
    import yaml

    parameters = scene.core.parameters if parameters is None else parameters
    grips = grips or {}
    unknown = [g for g in grips if g not in list(scene.core.grip_names())]
    if unknown:
        raise ValueError(f"scene_document: the scene has no grip {unknown[0]!r} ({', '.join(scene.core.grip_names())})")

    folder = Path(out_path).parent
    offsets = [np.asarray(o, dtype=float) for o in parameters.grip_offsets]
    grip_names = list(scene.core.grip_names())
    source = scene.info.get("file")
    if source:
        doc = yaml.safe_load(Path(source).read_text())
        base = Path(source).parent
        obj = doc["object"]
        obj["mesh"] = _relative(base / obj["mesh"], folder)
        if isinstance(doc.get("robot"), dict):
            for key in ("urdf", "collision_spheres"):
                if key in doc["robot"]:
                    doc["robot"][key] = _relative(base / doc["robot"][key], folder)
        materials = list(parameters.materials)
        if len(materials) > 1:
            # every region written out: the fit replaces them all
            obj["regions"] = {str(r): _material_dict(m) for r, m in zip(scene.mesh.region_names, materials)}
        else:
            obj["material"] = _material_dict(materials[0])
        for name, o in zip(grip_names, offsets):
            g = doc["grips"][name]
            if name in grips:
                g = doc["grips"][name] = {"link": g["link"], **grips[name]}
            g["offset"] = [float(v) for v in o]
        doc["stiffness"] = float(parameters.grip_stiffness)
        if name:
            doc["name"] = name
        return doc
    if "mesh_file" not in scene.info or "placement" not in scene.info:
        raise ValueError(f"scene {scene.name!r} was not built from a mesh file pliant can name; "
                         "write its scene file (pliant.scene_file) by hand")
    R, t = scene.info["placement"]
    theta0 = np.asarray(scene.core.theta0)
    named = [k for k, q in scene.robot.configurations.items() if np.array_equal(np.asarray(q), theta0)]
    links = scene.core.grip_links()
    return {
        "name": name or scene.name,
        "robot": "yumi",
        "theta0": named[0] if named else [float(v) for v in np.degrees(theta0)],
        "object": {
            "mesh": _relative(scene.info["mesh_file"], folder),
            "placement": {"position": [float(v) for v in t], "rotation_deg": _rotation_deg(np.asarray(R))},
            "material": _material_dict(parameters.material),
        },
        "grips": {name: {"link": scene.robot.link_names[link],
                         **(grips[name] if name in grips else {"nodes": [int(n) for n in nodes]}),
                         "offset": [float(v) for v in o]}
                  for name, link, nodes, o in zip(grip_names, links, scene.core.grip_node_sets(), offsets)},
        "stiffness": float(parameters.grip_stiffness),
        "gravity": [float(v) for v in scene.gravity],
    }
