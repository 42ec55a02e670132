"""Quasi-static equilibrium of an elastic object: the Pythonic layer over the C++ statics core.

:class:`ElasticBody` bundles a mesh, its material, gravity and any anchor springs with a Newton
statics solver. All quantities are SI: metres, newtons, pascals, kilograms.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._core import fem as _fem
from .mesh import TetMesh

Material = _fem.Material
NeoHookeanEnergy = _fem.NeoHookeanEnergy
GravityEnergy = _fem.GravityEnergy
AnchorSprings = _fem.AnchorSprings
StaticsProblem = _fem.StaticsProblem
StaticsSolver = _fem.StaticsSolver
StaticsOptions = _fem.StaticsOptions
StaticsSummary = _fem.StaticsSummary
StaticsStatus = _fem.StaticsStatus
PsdProjection = _fem.PsdProjection

__all__ = [
    "ElasticBody",
    "Material",
    "NeoHookeanEnergy",
    "GravityEnergy",
    "AnchorSprings",
    "StaticsProblem",
    "StaticsSolver",
    "StaticsOptions",
    "StaticsSummary",
    "StaticsStatus",
    "PsdProjection",
    "STANDARD_GRAVITY",
    "MATERIAL_PARAMETERS",
    "region_parameter",
    "default_anchor_stiffness",
]

#: Gravity along -z of the robot base (m/s^2).
STANDARD_GRAVITY = (0.0, 0.0, -9.81)


#: The anchors' default stiffness keeps each anchored node within this distance (m) of its
#: target under the object's whole weight, whatever the material.
ANCHOR_SLIP_TOLERANCE = 1e-6


def default_anchor_stiffness(mesh: TetMesh, material: Material, gravity=STANDARD_GRAVITY,
                             anchored_nodes: int | None = None) -> float:
    """K = max(10 E h, W / (n * 1 um)) (N/m): h the mean edge length, W the object's weight, n the
    number of anchored nodes (default: all nodes, the weakest floor).

    A node's own elastic stiffness is about E h, so 10 E h holds a node within a small fraction of
    a millimetre under the object's weight (the 320 mm foam bar: 0.4 um) while keeping the Newton
    matrix well conditioned (condition grows only by about 10). For a very soft material (E of a
    few Pa) that is not enough: with the floor, the whole weight shared evenly by the anchored
    nodes moves them by ANCHOR_SLIP_TOLERANCE (the most loaded node a few times more: 3.4 um on the
    default bar at E = 1 Pa, against metres without the floor).
    """
    return max(10.0 * material.youngs_modulus * mesh.mean_edge_length,
               weight_floor_stiffness(mesh, material, gravity, anchored_nodes))


#: A material's parameters, by the names scene files, studies and parameter sensitivities use.
MATERIAL_PARAMETERS = ("youngs_modulus", "poisson_ratio", "density")


def region_parameter(name: str) -> tuple[str, str] | None:
    """(material parameter, region) of one region's parameter name, e.g. youngs_modulus_insert ->
    ("youngs_modulus", "insert"); None for any other name."""
    for kind in MATERIAL_PARAMETERS:
        if name.startswith(kind + "_") and len(name) > len(kind) + 1:
            return kind, name[len(kind) + 1:]
    return None


def object_weight(mesh: TetMesh, material, gravity=STANDARD_GRAVITY) -> float:
    """The object's weight (N); ``material`` is one Material, or a list of one per region of the mesh."""
    g = float(np.linalg.norm(np.asarray(gravity, dtype=np.float64)))
    if isinstance(material, (list, tuple)):
        volumes = np.bincount(np.asarray(mesh.element_regions), weights=np.asarray(mesh.rest_volumes),
                              minlength=len(material))
        return float(sum(m.density * v for m, v in zip(material, volumes))) * g
    return material.density * mesh.total_volume * g


def weight_floor_stiffness(mesh: TetMesh, material, gravity=STANDARD_GRAVITY,
                           held_nodes: int | None = None) -> float:
    """W / (n * ANCHOR_SLIP_TOLERANCE) (N/m): the spring stiffness at which the whole weight,
    shared evenly by n held nodes (default: all nodes), moves them by the tolerance."""
    n = mesh.num_nodes if held_nodes is None else max(1, int(held_nodes))
    return object_weight(mesh, material, gravity) / (n * ANCHOR_SLIP_TOLERANCE)


class ElasticBody:
    """An elastic object under gravity, optionally held by anchor springs, and its equilibrium.

    >>> body = ElasticBody(pliant.mesh.default_bar())
    >>> ends = body.nodes_where(lambda X: np.abs(X[:, 0]) >= 0.14)
    >>> body.anchor(ends)                      # hold both ends where they are at rest
    >>> summary = body.solve()
    >>> body.positions                         # (n, 3) equilibrium positions, metres
    """

    def __init__(
        self,
        mesh: TetMesh,
        material: Material | None = None,
        gravity: Sequence[float] = STANDARD_GRAVITY,
        options: StaticsOptions | None = None,
    ) -> None:
        self.mesh = mesh
        self._material = material if material is not None else Material()
        self._material.validate()
        self._built_with = self._material_values()
        g = np.asarray(gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be 3 finite numbers (m/s^2), got {gravity!r}")
        self.gravity = g
        self.problem = StaticsProblem(mesh)
        self.elastic = NeoHookeanEnergy(mesh, self._material)
        self.gravity_energy = GravityEnergy(mesh, self._material.density, g)
        self.problem.add_energy(self.elastic)
        self.problem.add_energy(self.gravity_energy)
        self.anchors: list[AnchorSprings] = []
        self.solver = StaticsSolver(self.problem, options if options is not None else StaticsOptions())
        self.last_summary: StaticsSummary | None = None

    @property
    def material(self) -> Material:
        """The material the energies were built with (fixed: build a new body for another one)."""
        return self._material

    def _material_values(self) -> tuple[float, float, float]:
        m = self._material
        return (m.youngs_modulus, m.poisson_ratio, m.density)

    def _check_material(self) -> None:
        # The energies copied the material when the body was made; a later edit of its fields
        # would silently not apply, so it is refused where the body is next used.
        now = self._material_values()
        if now != self._built_with:
            names = ("youngs_modulus", "poisson_ratio", "density")
            changes = ", ".join(f"{n} {a:g} -> {b:g}" for n, a, b in zip(names, self._built_with, now) if a != b)
            raise ValueError(f"ElasticBody: the material was changed after the body was built ({changes}); "
                             "the energies keep the material they were built with: build a new ElasticBody")

    # --- set-up -------------------------------------------------------------------------------
    def nodes_where(self, predicate) -> np.ndarray:
        """Indices of nodes whose rest positions satisfy ``predicate(X) -> bool array``."""
        mask = np.asarray(predicate(self.mesh.rest_positions), dtype=bool)
        if mask.shape != (self.mesh.num_nodes,):
            raise ValueError(f"predicate must return ({self.mesh.num_nodes},) booleans, got {mask.shape}")
        return np.flatnonzero(mask).astype(np.int64)

    def anchor(self, nodes, targets=None, stiffness: float | None = None) -> AnchorSprings:
        """Pull ``nodes`` toward ``targets`` ((k, 3) m; default: their rest positions) with springs
        of stiffness K (N/m; default :func:`default_anchor_stiffness`). Returns the term, whose
        ``set_targets`` moves them later."""
        nodes = np.asarray(nodes, dtype=np.int64).reshape(-1)
        if nodes.size == 0:
            raise ValueError("anchor: no nodes given")
        if targets is None:
            bad = nodes[(nodes < 0) | (nodes >= self.mesh.num_nodes)]
            if bad.size:
                raise IndexError(f"anchor: node index {int(bad[0])} outside [0, {self.mesh.num_nodes})")
            targets = self.mesh.rest_positions[nodes]
        targets = np.ascontiguousarray(targets, dtype=np.float64)
        self._check_material()
        k = (default_anchor_stiffness(self.mesh, self._material, self.gravity, nodes.size) if stiffness is None
             else float(stiffness))
        term = AnchorSprings(self.mesh.num_nodes, nodes, targets, k)
        self.problem.add_energy(term)
        self.anchors.append(term)
        return term

    # --- solving ------------------------------------------------------------------------------
    def solve(self, start=None) -> StaticsSummary:
        """Newton solve from ``start`` ((n, 3) m) or from the last solution (warm start).

        Failure is reported in the returned summary's ``status`` and ``message``; positions stay
        finite (the last admissible iterate, or unchanged for a rejected start)."""
        self._check_material()
        if start is not None:
            start = np.ascontiguousarray(start, dtype=np.float64)
        self.last_summary = self.solver.solve(start)
        return self.last_summary

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) current positions (m)."""
        return self.solver.positions

    @property
    def displacements(self) -> np.ndarray:
        """(n, 3) positions minus rest positions (m)."""
        return self.solver.positions - self.mesh.rest_positions

    def forces(self, positions=None) -> np.ndarray:
        """(n, 3) net nodal forces -dE/dx (N) at ``positions`` (default: current)."""
        x = self.positions if positions is None else np.ascontiguousarray(positions, dtype=np.float64)
        return -self.problem.gradient(x)

    @property
    def weight(self) -> float:
        """Total weight of the object (N)."""
        return self.gravity_energy.weight

    def max_sag(self) -> float:
        """Largest downward displacement along gravity of any node (m)."""
        gnorm = np.linalg.norm(self.gravity)
        if gnorm == 0:
            return 0.0
        return float(np.max(self.displacements @ (self.gravity / gnorm)))

    def export(self, path, **extra) -> None:
        """Write the current state as ``.npz`` or ``.vtu`` (see :mod:`pliant.export`)."""
        from .export import export_state

        export_state(path, self, **extra)

    def __repr__(self) -> str:
        return (
            f"ElasticBody({self.mesh!r}, {self.material!r}, gravity={tuple(self.gravity)}, "
            f"anchors={sum(len(a.nodes) for a in self.anchors)})"
        )
