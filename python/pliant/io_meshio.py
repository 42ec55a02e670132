"""Mesh formats read and written through meshio: those pliant has no reader of its own for.

pliant's own readers (``.msh`` ASCII, ``.vtu``, ``.mesh``, in :mod:`pliant.io`) name the line of a
malformed file; meshio does not, and on some malformed files it exits the interpreter instead of
raising. So those formats stay with pliant's readers, and meshio takes the rest: binary Gmsh
``.msh`` and every other format meshio reads (Abaqus ``.inp``, legacy VTK ``.vtk``, XDMF
``.xdmf``/``.xmf`` with h5py, MED, Netgen ``.vol``, SU2, ...), and writes ``.vtk``, ``.xdmf`` and
``.inp``. Either way the mesh then goes through the same checks (orientation, degenerate
elements, NaN coordinates, index ranges) when it becomes a TetMesh.
"""

from __future__ import annotations

import os
from os import PathLike

import numpy as np

#: suffix -> meshio's file format name, for the formats written through meshio (and read: any
#: other suffix meshio knows is read through it too, see read_format)
MESHIO_FORMATS = {".vtk": "vtk", ".xdmf": "xdmf", ".xmf": "xdmf", ".inp": "abaqus"}


def read_format(path: PathLike) -> str | None:
    """meshio's file format for reading this path (by its longest known ending, e.g. ``.vol.gz``),
    or None when neither pliant's list nor meshio knows it (or meshio is not installed)."""
    name = os.path.basename(os.fspath(path)).lower()
    suffix = os.path.splitext(name)[1]
    if suffix in MESHIO_FORMATS:
        return MESHIO_FORMATS[suffix]
    try:
        import meshio
    except ImportError:
        return None
    endings = [e for e in meshio.extension_to_filetypes if name.endswith(e)]
    return meshio.extension_to_filetypes[max(endings, key=len)][0] if endings else None


class MeshioFailure(ValueError):
    """What went wrong reading a file through meshio, without the path (pliant.io adds it)."""


def _meshio(action: str):
    try:
        import meshio
    except ImportError:
        raise MeshioFailure(f"{action} this format needs meshio (pip install meshio)") from None
    return meshio


def read_with_meshio(path: PathLike, file_format: str | None = None):
    """Read a tetrahedral mesh through meshio: (points, tets, point_data, cell_data) of its
    4-node tetrahedra (the cell data of those). Raises MeshioFailure saying what is wrong."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{os.fspath(path)}: no such file")
    meshio = _meshio("reading")
    try:
        m = meshio.read(os.fspath(path), file_format=file_format)
    except (Exception, SystemExit) as e:  # meshio exits on some malformed files
        raise MeshioFailure(f"not a readable {file_format or 'mesh'} file ({type(e).__name__}: {e})") from None
    points = np.asarray(m.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise MeshioFailure(f"points must have 3 coordinates, got shape {points.shape}")
    blocks = [i for i, c in enumerate(m.cells) if c.type == "tetra"]
    if not blocks:
        kinds = sorted({c.type for c in m.cells}) or ["none"]
        hint = (" (higher-order tetrahedra are not supported; use 4-node ones)" if "tetra10" in kinds else
                " (a surface: 'pliant mesh tetrahedralize' fills a closed one with tetrahedra)"
                if set(kinds) <= {"triangle", "quad", "line", "vertex"} else "")
        raise MeshioFailure(f"no 4-node tetrahedra in the file (cells: {', '.join(kinds)}){hint}")
    tets = np.concatenate([np.asarray(m.cells[i].data, dtype=np.int64) for i in blocks])
    point_data = {k: np.asarray(v) for k, v in m.point_data.items() if len(v) == len(points)}
    cell_data = {}
    for name, per_block in m.cell_data.items():
        arrays = [np.asarray(per_block[i]) for i in blocks]
        if all(len(a) == len(m.cells[i].data) for a, i in zip(arrays, blocks)):
            cell_data[name] = np.concatenate(arrays)
    return points, tets, point_data, cell_data


def write_with_meshio(path: PathLike, points, tets, point_data=None, cell_data=None) -> None:
    """Write a tetrahedral mesh through meshio, in the format of the path's suffix."""
    meshio = _meshio("writing")
    suffix = os.path.splitext(os.fspath(path))[1].lower()
    m = meshio.Mesh(np.asarray(points, dtype=np.float64), [("tetra", np.asarray(tets, dtype=np.int64))],
                    point_data=dict(point_data or {}),
                    cell_data={k: [np.asarray(v)] for k, v in (cell_data or {}).items()})
    try:
        meshio.write(os.fspath(path), m, file_format=MESHIO_FORMATS[suffix])
    except OSError:
        raise
    except (Exception, SystemExit) as e:
        raise ValueError(f"{os.fspath(path)}: meshio could not write it ({type(e).__name__}: {e})") from None
