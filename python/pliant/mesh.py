"""Tetrahedral meshes: construction, generators, file input/output and pliant's default meshes.

Positions are (n, 3) float64 arrays in metres, elements (m, 4) int64 arrays of node indices.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from . import io as _io
from ._core import mesh as _mesh
from .data import mesh_path

TetMesh = _mesh.TetMesh
SurfaceMesh = _mesh.SurfaceMesh
load_surface_mesh = _mesh.load_surface_mesh
winding_numbers = _mesh.winding_numbers

__all__ = [
    "TetMesh",
    "SurfaceMesh",
    "make_box",
    "make_square_frame",
    "make_bar",
    "load_mesh",
    "save_mesh",
    "load_surface_mesh",
    "winding_numbers",
    "default_bar",
    "default_frame",
    "BAR_LENGTH",
    "BAR_WIDTH",
    "DEFAULT_BAR_FILE",
    "DEFAULT_FRAME_FILE",
]

#: The paper's foam bar: 320 mm long (x), 30 x 30 mm section.
BAR_LENGTH = 0.32
BAR_WIDTH = 0.03
DEFAULT_BAR_FILE = "bar_320x30x30.msh"
DEFAULT_FRAME_FILE = "frame_330x30x15.msh"


def make_box(size, cells, center=(0.0, 0.0, 0.0)) -> TetMesh:
    """Box of edge lengths ``size`` (3 values, m) centred at ``center``, on a grid of
    ``cells`` (3 counts) hexahedra each split into 6 positively oriented tetrahedra
    (Kuhn split, conforming across cells)."""
    size = np.asarray(size, dtype=np.float64).reshape(-1)
    center = np.asarray(center, dtype=np.float64).reshape(-1)
    cells = [int(c) for c in np.asarray(cells).reshape(-1)]
    if size.shape != (3,) or center.shape != (3,) or len(cells) != 3:
        raise ValueError(f"make_box: size, cells and center need 3 values each, got {size}, {cells}, {center}")
    return _mesh.make_box(size, cells, center)


def make_square_frame(
    outer_size: float = 0.2, bar_width: float = 0.03, thickness: float = 0.015, cells_across: int = 3, layers: int = 2
) -> TetMesh:
    """Square frame in the x-y plane centred at the origin (m): outer side ``outer_size``,
    bars ``bar_width`` wide with ``cells_across`` cells, ``thickness`` along z in ``layers``."""
    return _mesh.make_square_frame(float(outer_size), float(bar_width), float(thickness), int(cells_across), int(layers))


def make_bar(cells_across: int = 3, length: float = BAR_LENGTH, width: float = BAR_WIDTH) -> TetMesh:
    """The bar along x centred at the origin, square section, with cubic-ish cells.

    ``cells_across`` cells span the section; the cell count along the bar keeps cells close to
    cubes. cells_across = 3 gives the default 1458-tet bar, 6 gives 11664 tets, 12 gives 93312.
    """
    # 27 cells along for 3 across on the 320 mm bar (cells 11.9 mm long), scaled alike
    along = max(1, int(round(9 * cells_across * (length / BAR_LENGTH) * (BAR_WIDTH / width))))
    return make_box(size=[length, width, width], cells=[along, cells_across, cells_across])


def load_mesh(path: str | PathLike, fix_orientation: bool = False) -> TetMesh:
    """Read a tetrahedral mesh from Gmsh ``.msh``, VTK ``.vtu`` or Medit ``.mesh``.

    ``fix_orientation=True`` swaps two nodes of every negatively oriented element instead of
    rejecting it (many exporters use the opposite convention). Malformed files raise
    :class:`pliant.io.MeshFormatError` (a ValueError) naming the file and line; invalid
    geometry raises ValueError naming the element.
    """
    data = _io.read_tet_mesh(path)
    tets = np.array(data.tets, dtype=np.int64, copy=True)
    if fix_orientation:
        X = data.points
        a, b, c, d = (X[tets[:, k]] for k in range(4))
        neg = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) < 0
        tets[neg, 2], tets[neg, 3] = tets[neg, 3].copy(), tets[neg, 2].copy()
    try:
        return TetMesh(np.ascontiguousarray(data.points, dtype=np.float64), tets)
    except ValueError as err:
        raise ValueError(f"{Path(path)}: {err}") from None


def save_mesh(path: str | PathLike, mesh: TetMesh, point_data=None, cell_data=None) -> None:
    """Write a mesh's rest state (with optional data arrays) as ``.msh``, ``.vtu`` or ``.mesh``."""
    _io.write_tet_mesh(path, mesh.rest_positions, mesh.tets, point_data=point_data, cell_data=cell_data)


def default_bar() -> TetMesh:
    """The shipped 320 x 30 x 30 mm bar (1458 tets), along x, centred at the origin."""
    return load_mesh(mesh_path(DEFAULT_BAR_FILE))


def default_frame() -> TetMesh:
    """The shipped 330 mm square frame (30 mm bars, 15 mm thick) in the x-y plane: its opposite
    bars' centre lines are 0.30 m apart, the grasp distance of YuMi's reference pose."""
    return load_mesh(mesh_path(DEFAULT_FRAME_FILE))
