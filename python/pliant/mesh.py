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
    "place_mesh",
    "with_positions",
    "with_regions",
    "make_bar_with_insert",
    "REGION_LABELS",
    "interpolate_on_mesh",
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
    "closest_points_on_triangles",
    "nearest_surface_point",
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


def place_mesh(mesh: TetMesh, rotation, translation) -> TetMesh:
    """The mesh with rest positions R X + t (a proper rotation keeps elements positively oriented)."""
    R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("rotation must be a proper 3 x 3 rotation matrix")
    X = mesh.rest_positions @ R.T + np.asarray(translation, dtype=np.float64)
    return with_positions(mesh, X)


def with_regions(mesh: TetMesh, element_regions, region_names) -> TetMesh:
    """The mesh made of material regions: element e in region ``element_regions[e]`` (0-based),
    named ``region_names[that]``."""
    return TetMesh(np.ascontiguousarray(mesh.rest_positions), mesh.tets,
                   np.asarray(element_regions, dtype=np.int64), list(region_names))


def make_bar_with_insert(insert_length: float = 0.08, cells_across: int = 3) -> TetMesh:
    """The paper's bar (:func:`make_bar`) of two materials: region ``insert``, the elements whose
    centroid lies within ``insert_length`` / 2 of the bar's middle (e.g. a stiffer core glued in),
    and region ``foam``, the rest."""
    bar = make_bar(cells_across)
    centroids = bar.rest_positions[bar.tets].mean(axis=1)
    return with_regions(bar, (np.abs(centroids[:, 0]) < insert_length / 2).astype(np.int64), ["foam", "insert"])


def with_positions(mesh: TetMesh, rest_positions) -> TetMesh:
    """The same elements (and material regions) at other rest positions."""
    X = np.ascontiguousarray(rest_positions, dtype=np.float64)
    if mesh.region_names:
        return TetMesh(X, mesh.tets, mesh.element_regions, mesh.region_names)
    return TetMesh(X, mesh.tets)


#: Cell arrays read as material-region labels, first found first: Gmsh physical volumes, Medit
#: references, or an integer array named ``region`` (e.g. in a .vtu).
REGION_LABELS = ("gmsh:physical", "medit:ref", "region")


def _region_labels(path, data) -> tuple[np.ndarray, list[str]]:
    """Each element's region (0..R-1, ordered by label) and the regions' names: the Gmsh physical
    names where the file has them, else the labels themselves."""
    for key in REGION_LABELS:
        labels = data.cell_data.get(key)
        if labels is None:
            continue
        labels = np.asarray(labels)
        if labels.ndim != 1 or not np.all(np.isfinite(labels)) or not np.all(labels == np.round(labels)):
            raise ValueError(f"{Path(path)}: cell data {key!r} must be one integer label per element")
        if key == "gmsh:physical" and not np.any(labels):
            continue  # no physical volumes: no regions
        tags, index = np.unique(labels.astype(np.int64), return_inverse=True)
        names = [data.physical_names.get(int(t), str(int(t))) for t in tags]
        return index.reshape(-1).astype(np.int64), names
    raise ValueError(f"{Path(path)}: the mesh has no material regions: label its elements with Gmsh physical "
                     f"volumes, Medit references or an integer cell array 'region'")


def interpolate_on_mesh(mesh: TetMesh, values, points) -> np.ndarray:
    """Values given at a mesh's nodes ((n, k), or (n,)), interpolated linearly (barycentric in
    the rest tetrahedron holding each point) at rest-space ``points`` (m, 3).

    A point outside the mesh (a coarser mesh of a curved object misses slivers of it) takes the
    tetrahedron it is least outside of, extrapolated linearly. Used to carry a coarse mesh's
    equilibrium over to a finer mesh of the same object."""
    X = np.asarray(mesh.rest_positions, dtype=np.float64)
    T = np.asarray(mesh.tets, dtype=np.int64)
    V = np.asarray(values, dtype=np.float64)
    P = np.asarray(points, dtype=np.float64)
    if V.shape[0] != len(X):
        raise ValueError(f"interpolate_on_mesh: {V.shape[0]} values for a mesh of {len(X)} nodes")
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"interpolate_on_mesh: points must be (m, 3), got {P.shape}")
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(P))):
        raise ValueError("interpolate_on_mesh: values and points must be finite")
    origin = X[T[:, 0]]
    edges = np.stack([X[T[:, k]] - origin for k in (1, 2, 3)], axis=2)  # (t, 3, 3), columns are edges
    inverse = np.linalg.inv(edges)

    def weights_in(p, tets):  # barycentric coordinates of points p (m, 3) in tets (m, c): (m, c, 4)
        b = np.einsum("mcij,mcj->mci", inverse[tets], p[:, None, :] - origin[tets])
        return np.concatenate([1.0 - b.sum(axis=2, keepdims=True), b], axis=2)

    def best_of(p, tets):  # the candidate each point is inside of (or least outside of)
        w = weights_in(p, tets)
        k = np.argmax(w.min(axis=2), axis=1)
        rows = np.arange(len(p))
        return tets[rows, k], w[rows, k], w[rows, k].min(axis=1)

    # candidates: the tetrahedra with the nearest centroids; points inside none of them (a
    # coarse mesh's slivers) are searched against every tetrahedron
    from scipy.spatial import cKDTree

    centroids = X[T].mean(axis=1)
    k = min(len(T), 24)
    _, near = cKDTree(centroids).query(P, k=k)
    near = np.asarray(near, dtype=np.int64).reshape(len(P), k)
    tet, weights, inside = best_of(P, near)
    missed = np.flatnonzero(inside < -1e-9)
    chunk = max(1, 2_000_000 // len(T))
    for start in range(0, len(missed), chunk):
        m = missed[start:start + chunk]
        every = np.broadcast_to(np.arange(len(T)), (len(m), len(T)))
        tet[m], weights[m], _ = best_of(P[m], every)
    corner_values = V[T[tet]]  # (m, 4, ...)
    return np.einsum("mk,mk...->m...", weights, corner_values)


def _kuhn_solid(points: np.ndarray, corners: np.ndarray) -> TetMesh:
    """Tetrahedra of hexahedral cells ((m, 8) node indices, corner k at grid offset (k & 1,
    k >> 1 & 1, k >> 2 & 1)), six per cell around its 0-7 diagonal (the Kuhn split, which conforms
    across cells sharing a face), positively oriented, unused points dropped."""
    tets = np.concatenate([corners[:, [0, 1 << a, (1 << a) + (1 << b), 7]]
                           for a, b in ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))])
    p = points[tets]
    negative = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]) < 0
    tets[negative] = tets[negative][:, [0, 2, 1, 3]]
    used = np.unique(tets)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return TetMesh(np.ascontiguousarray(points[used]), np.ascontiguousarray(remap[tets]))


def _grid_corners(shape, periodic_y: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(i, j, k) cell indices and their (m, 8) corner node indices on an (nx+1, ny+1, nz+1) node
    grid (ny node columns when periodic in j: the last cell wraps to the first)."""
    nx, ny, nz = shape
    my = ny if periodic_y else ny + 1
    node = lambda i, j, k: (i * my + (j % my if periodic_y else j)) * (nz + 1) + k  # noqa: E731
    i, j, k = (a.reshape(-1) for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    corners = np.stack([node(i + (c & 1), j + (c >> 1 & 1), k + (c >> 2 & 1)) for c in range(8)], axis=1)
    return np.stack([i, j, k], axis=1), corners


def make_u_part(span: float = 0.30, arm_length: float = 0.15, width: float = 0.03, thickness: float = 0.02,
                cell: float = 0.01) -> TetMesh:
    """A U-shaped part in the x-y plane: two arms along +x whose centre lines are ``span`` apart
    (at y = +-span/2), from x = -cell (so a gripper at the origin of each arm holds its last 2
    cells) to x = arm_length - cell, joined by a base ``width`` wide at their far end; section
    ``width`` x ``thickness`` (z centred on 0); cubic cells of about ``cell`` (m)."""
    if not (span > 2 * width and arm_length > 2 * width and width > 0 and thickness > 0 and cell > 0):
        raise ValueError("make_u_part: need span > 2 width, arm_length > 2 width and positive sizes")
    nx, ny, nz = (max(1, int(round(v / cell))) for v in (arm_length, span + width, thickness))
    w = max(1, int(round(width / cell)))
    (i, j, k), corners = (lambda c, r: (c.T, r))(*_grid_corners((nx, ny, nz)))
    keep = (j < w) | (j >= ny - w) | (i >= nx - w)  # the two arms and the base
    gx, gy, gz = np.meshgrid(np.linspace(-cell, arm_length - cell, nx + 1), np.linspace(-(span + width) / 2,
                             (span + width) / 2, ny + 1), np.linspace(-thickness / 2, thickness / 2, nz + 1), indexing="ij")
    points = np.stack([gx.reshape(-1), gy.reshape(-1), gz.reshape(-1)], axis=1)
    return _kuhn_solid(points, corners[keep])


def make_ring(radius: float = 0.15, width: float = 0.02, thickness: float = 0.02, segments: int = 96,
              cells_across: int = 2) -> TetMesh:
    """A ring around the z axis: mean radius ``radius``, radial ``width`` x axial ``thickness``
    section with ``cells_across`` cells each way, ``segments`` cells around."""
    if not (0 < width < 2 * radius and thickness > 0 and segments >= 8 and cells_across >= 1):
        raise ValueError("make_ring: need 0 < width < 2 radius, thickness > 0, segments >= 8, cells_across >= 1")
    n = int(cells_across)
    _, corners = _grid_corners((n, int(segments), n), periodic_y=True)
    r, phi, z = np.meshgrid(np.linspace(radius - width / 2, radius + width / 2, n + 1),
                            np.arange(segments) * (2 * np.pi / segments),
                            np.linspace(-thickness / 2, thickness / 2, n + 1), indexing="ij")
    points = np.stack([(r * np.cos(phi)).reshape(-1), (r * np.sin(phi)).reshape(-1), z.reshape(-1)], axis=1)
    return _kuhn_solid(points, corners)


def load_mesh(path: str | PathLike, fix_orientation: bool = False, regions: bool = False) -> TetMesh:
    """Read a tetrahedral mesh from Gmsh ``.msh``, VTK ``.vtu`` or Medit ``.mesh`` (pliant's own
    readers), or ``.vtk``, ``.xdmf``, ``.inp`` and binary ``.msh`` (through meshio).

    ``fix_orientation=True`` swaps two nodes of every negatively oriented element instead of
    rejecting it (many exporters use the opposite convention). ``regions=True`` keeps the
    elements' material regions (see :data:`REGION_LABELS`; named by the Gmsh physical names, or
    by their labels), and raises ValueError when the file has none. Malformed files raise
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
    points = np.ascontiguousarray(data.points, dtype=np.float64)
    labels, names = _region_labels(path, data) if regions else (None, None)
    try:
        return TetMesh(points, tets, labels, names) if regions else TetMesh(points, tets)
    except ValueError as err:
        raise ValueError(f"{Path(path)}: {err}") from None


def save_mesh(path: str | PathLike, mesh: TetMesh, point_data=None, cell_data=None) -> None:
    """Write a mesh's rest state (with optional data arrays) as ``.msh``, ``.vtu`` or ``.mesh``,
    or through meshio as ``.vtk``, ``.xdmf`` or ``.inp``. A mesh's material regions are written
    as labels 1, 2, ... (Gmsh physical volumes with their names, Medit references, or a
    ``region`` cell array), so ``load_mesh(path, regions=True)`` reads them back."""
    cell_data = dict(cell_data or {})
    names = None
    if mesh.region_names:
        labels = np.asarray(mesh.element_regions, dtype=np.int64) + 1
        suffix = Path(path).suffix.lower()
        key = "gmsh:physical" if suffix == ".msh" else "medit:ref" if suffix == ".mesh" else "region"
        cell_data.setdefault(key, labels)
        if suffix == ".msh":
            names = {k + 1: n for k, n in enumerate(mesh.region_names)}
    _io.write_tet_mesh(path, mesh.rest_positions, mesh.tets, point_data=point_data, cell_data=cell_data,
                       physical_names=names)


def default_bar() -> TetMesh:
    """The shipped 320 x 30 x 30 mm bar (1458 tets), along x, centred at the origin."""
    return load_mesh(mesh_path(DEFAULT_BAR_FILE))


def default_frame() -> TetMesh:
    """The shipped 330 mm square frame (30 mm bars, 15 mm thick) in the x-y plane: its opposite
    bars' centre lines are 0.30 m apart, the grasp distance of YuMi's reference pose."""
    return load_mesh(mesh_path(DEFAULT_FRAME_FILE))


def closest_points_on_triangles(p, a, b, c) -> np.ndarray:
    """Closest points of triangles (a, b, c) to p (broadcast over leading axes); Ericson's
    region tests, vectorised."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("...j,...j", ab, ap), np.einsum("...j,...j", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("...j,...j", ab, bp), np.einsum("...j,...j", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("...j,...j", ab, cp), np.einsum("...j,...j", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = a + v[..., None] * ab + w[..., None] * ac  # interior
        # edge bc
        wbc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        out = np.where(m[..., None], b + np.nan_to_num(wbc)[..., None] * (c - b), out)
        # edge ac
        wac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out = np.where(m[..., None], a + np.nan_to_num(wac)[..., None] * ac, out)
        # edge ab
        vab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out = np.where(m[..., None], a + np.nan_to_num(vab)[..., None] * ab, out)
    # vertex regions
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out

def nearest_surface_point(mesh: TetMesh, point) -> tuple[np.ndarray, np.ndarray]:
    """The point of the mesh's rest boundary nearest to ``point`` (m), as the three nodes of its
    boundary triangle and barycentric weights on them (non-negative, summing to 1)."""
    p = np.asarray(point, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"nearest_surface_point: point must be 3 finite coordinates (m), got {point!r}")
    faces = np.asarray(mesh.boundary_faces(), dtype=np.int64)
    X = mesh.rest_positions
    a, b, c = X[faces[:, 0]], X[faces[:, 1]], X[faces[:, 2]]
    q = closest_points_on_triangles(p[None, :], a, b, c)
    k = int(np.argmin(np.linalg.norm(q - p, axis=1)))
    # weights of q in its triangle: solve q - a = v (b - a) + w (c - a) in the triangle's plane
    e1, e2, d = b[k] - a[k], c[k] - a[k], q[k] - a[k]
    G = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    v, w = np.linalg.solve(G, [e1 @ d, e2 @ d])
    weights = np.clip([1.0 - v - w, v, w], 0.0, 1.0)
    return faces[k].copy(), weights / weights.sum()
