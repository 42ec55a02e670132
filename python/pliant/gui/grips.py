"""Grips picked for a scene: per grip a box in its gripper link's frame at theta0, the nodes it
selects (the GUI draws them red) and the scene file that records them (:class:`GripEditor`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..scene_file import read_scene_file, region_gaps, scene_document

#: margin (m) around the held nodes of the box a grip starts with, so that they all lie inside
START_MARGIN = 1e-3


class GripEditor:
    """The grip regions of ``scene`` being edited. Each grip starts as the box (in its link's
    frame at theta0) around the nodes it holds now, ``START_MARGIN`` wider on every side; move and
    resize it with :meth:`set_box`, read what it selects with :meth:`nodes`, and write the scene
    file with :meth:`save` (which reads it back, so what is saved loads)."""

    def __init__(self, scene) -> None:
        self.scene = scene
        core = scene.core
        self.names = list(core.grip_names())
        links = list(core.grip_links())
        self.links = {n: scene.robot.link_names[k] for n, k in zip(self.names, links)}
        poses = scene.robot.forward_kinematics(np.asarray(core.theta0))
        self._poses = {n: poses[k] for n, k in zip(self.names, links)}
        self._rest = np.asarray(scene.mesh.rest_positions)
        self._boxes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, nodes in zip(self.names, core.grip_node_sets()):
            T = self._poses[name]
            local = (self._rest[np.asarray(nodes)] - T[:3, 3]) @ T[:3, :3]
            lo, hi = local.min(axis=0) - START_MARGIN, local.max(axis=0) + START_MARGIN
            self._boxes[name] = ((lo + hi) / 2, hi - lo)
        self._selection: dict[str, np.ndarray] = {}  # nodes per grip, for the boxes as they are
        self.edited = False  #: a box was changed since the start

    def _check_name(self, name: str) -> None:
        if name not in self._boxes:
            raise ValueError(f"no grip {name!r}; the scene's grips: {', '.join(self.names)}")

    def box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(center, size) of the grip's box (m, in its link's frame at theta0)."""
        self._check_name(name)
        c, s = self._boxes[name]
        return c.copy(), s.copy()

    def set_box(self, name: str, center, size) -> None:
        """Move and resize a grip's box (m, in its link's frame at theta0)."""
        self._check_name(name)
        c = np.asarray(center, dtype=np.float64).reshape(-1)
        s = np.asarray(size, dtype=np.float64).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"grip {name!r}: the box's center must be 3 finite numbers (m), got {center!r}")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or not np.all(s > 0):
            raise ValueError(f"grip {name!r}: the box's size must be 3 positive numbers (m), got {size!r}")
        self._boxes[name] = (c, s)
        self._selection.pop(name, None)
        self.edited = True

    def nodes(self, name: str) -> np.ndarray:
        """The nodes the grip's box selects (indices of the mesh)."""
        self._check_name(name)
        if name not in self._selection:  # the GUI asks at every redraw
            c, s = self._boxes[name]
            self._selection[name] = np.flatnonzero(region_gaps(self._rest, self._poses[name], ("box", c, s)) == 0.0)
        return self._selection[name].copy()

    def selected(self) -> np.ndarray:
        """Every node some grip's box selects."""
        return np.unique(np.concatenate([self.nodes(n) for n in self.names]))

    def problems(self) -> list[str]:
        """What keeps the boxes from being a scene's grips: a box that selects no node (with how
        far the nearest is), a node two boxes both select."""
        out, owner = [], {}
        for name in self.names:
            c, s = self._boxes[name]
            gap = region_gaps(self._rest, self._poses[name], ("box", c, s))
            nodes = np.flatnonzero(gap == 0.0)
            if nodes.size == 0:
                out.append(f"grip {name!r}: its box selects no node (the nearest is {gap.min() * 1e3:.1f} mm outside it)")
            shared = [int(n) for n in nodes if int(n) in owner]
            if shared:
                out.append(f"grips {owner[shared[0]]!r} and {name!r} both hold {len(shared)} node(s), e.g. "
                           f"{shared[0]}: their boxes overlap")
            owner.update({int(n): name for n in nodes})
        return out

    def document(self, out_path) -> dict:
        """The scene file (as a dict) of the scene with these grip boxes."""
        grips = {n: {"box": {"center": [round(float(v), 7) for v in c], "size": [round(float(v), 7) for v in s]}}
                 for n, (c, s) in self._boxes.items()}
        return scene_document(self.scene, out_path, grips=grips)

    def save(self, path):
        """Write the scene file at ``path`` and read it back (a SceneDescription); ValueError,
        and nothing written, while :meth:`problems` has something to say."""
        import yaml

        problems = self.problems()
        if problems:
            raise ValueError("cannot save the grips: " + "; ".join(problems))
        path = Path(path)
        if not path.parent.is_dir():
            raise ValueError(f"cannot save the grips: the folder {str(path.parent)!r} does not exist")
        text = yaml.safe_dump(self.document(path), sort_keys=False, default_flow_style=None, width=120)
        path.write_text(f"# grips picked in pliant gui: a box per gripper in its link's frame at theta0\n{text}")
        return read_scene_file(path)
