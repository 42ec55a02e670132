"""Tetrahedral meshes from closed surfaces: the STL (or OBJ, PLY, ...) of the foam part a user has,
from CAD or a scan, made into a pliant TetMesh (``pliant mesh tetrahedralize``).

The mesher is Gmsh (``pip install gmsh``): maintained, on PyPI for every platform, and able to
remesh a triangulated surface at the requested element size before filling it, so the long thin
triangles of CAD exports do not become flat tetrahedra. Gmsh is GPL-2.0-or-later: pliant neither
ships nor links it, it runs it in a child process (which also keeps a crash of the mesher, or its
signal handlers, out of the caller's process). fTetWild (MPL-2.0) would repair self-intersecting
scans instead of refusing them, but it has no maintained wheels on PyPI.

pliant checks the surface first and refuses, naming the problem, what cannot bound a solid: open
edges, edges shared by more than two triangles, triangles of zero area, inconsistent orientation.
Self-intersections are left to Gmsh, whose refusal is reported as such. Nothing is repaired
silently. The result comes with a quality report: element count, smallest dihedral angle, and the
mesh's volume against the volume the surface encloses.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .mesh import SurfaceMesh, TetMesh, load_surface_mesh

#: Seconds a meshing run may take before it is given up.
MESHER_TIMEOUT = 600.0
#: Element-count bound: a size so small it would exhaust memory is refused before meshing.
MAX_TETS = 5_000_000


@dataclass
class MeshQuality:
    """What a tetrahedralization produced (SI units)."""

    num_nodes: int
    num_tets: int
    min_dihedral_deg: float      #: smallest dihedral angle of any tet (degrees; 70.5 for a regular one)
    volume: float                #: total volume of the tets (m^3)
    enclosed_volume: float       #: volume the input surface encloses (m^3)
    surface_triangles: int

    @property
    def volume_error(self) -> float:
        """Relative difference of the mesh's volume from the enclosed volume."""
        return abs(self.volume - self.enclosed_volume) / self.enclosed_volume

    def __str__(self) -> str:
        return (f"{self.num_nodes} nodes, {self.num_tets} tets, smallest dihedral angle {self.min_dihedral_deg:.1f} deg, "
                f"volume {self.volume * 1e6:.3f} cm^3 against {self.enclosed_volume * 1e6:.3f} cm^3 enclosed "
                f"({100 * self.volume_error:.2f} % off), from {self.surface_triangles} surface triangles")


def parse_size(text) -> float:
    """An element size in metres from a number (metres) or a length with a unit: "5mm", "0.5 cm", "0.005"."""
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(mm|cm|m)?\s*", str(text))
        if m is None:
            raise ValueError(f"size must be a length such as 5mm, 0.5cm or 0.005 (m), got {text!r}")
        try:
            value = float(m.group(1)) * {"mm": 1e-3, "cm": 1e-2, "m": 1.0, None: 1.0}[m.group(2)]
        except ValueError:
            raise ValueError(f"size must be a length such as 5mm, 0.5cm or 0.005 (m), got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"size must be a positive length, got {text!r}")
    return value


def weld(vertices: np.ndarray, faces: np.ndarray, tolerance: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tolerance`` times the surface's size (an STL repeats every
    vertex in each of its triangles, and a loader keeps copies whose normals differ)."""
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-300)
    keys = np.round((vertices - vertices.min(axis=0)) / (tolerance * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return np.ascontiguousarray(vertices[first]), np.ascontiguousarray(inverse.reshape(-1)[faces])


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume a closed triangulated surface encloses (positive for outward-facing triangles)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def check_closed_surface(vertices: np.ndarray, faces: np.ndarray, name: str = "the surface") -> None:
    """Raise ValueError naming the problem unless the triangles bound a solid: every edge shared by
    exactly two triangles that traverse it in opposite directions, no triangle of zero area."""
    if len(faces) < 4:
        raise ValueError(f"{name} has {len(faces)} triangles: a closed surface needs at least 4")
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-300)
    flat = np.flatnonzero(area2 <= 1e-12 * scale * scale)
    if flat.size:
        raise ValueError(f"{name}: {flat.size} triangle(s) of zero area (e.g. triangle {flat[0]}, vertices "
                         f"{faces[flat[0]].tolist()}); remove degenerate triangles first")
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    undirected = np.sort(directed, axis=1)
    edges, counts = np.unique(undirected, axis=0, return_counts=True)
    open_edges = edges[counts == 1]
    if open_edges.size:
        e = open_edges[0]
        raise ValueError(f"{name} is not closed: {len(open_edges)} edge(s) belong to one triangle only (e.g. the "
                         f"edge between vertices {e[0]} and {e[1]} at {vertices[e[0]].round(6).tolist()}); "
                         "close the holes first (a solid needs a watertight surface)")
    shared = edges[counts > 2]
    if shared.size:
        e = shared[0]
        raise ValueError(f"{name} is not a manifold: {len(shared)} edge(s) belong to three or more triangles (e.g. "
                         f"the edge between vertices {e[0]} and {e[1]}); split the touching solids apart")
    _, directed_counts = np.unique(directed, axis=0, return_counts=True)
    if (directed_counts > 1).any():
        raise ValueError(f"{name} is not consistently oriented: {int((directed_counts > 1).sum())} edge(s) are "
                         "traversed the same way by both of their triangles (flipped triangles)")


def min_dihedral_angles(X: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The smallest of the six dihedral angles of each tet (degrees)."""
    p = X[T]  # (m, 4, 3)
    # outward normals of the four faces (opposite each vertex)
    faces = [(1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)]
    n = np.stack([np.cross(p[:, j] - p[:, i], p[:, k] - p[:, i]) for i, j, k in faces], axis=1)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    smallest = np.full(len(T), np.pi)
    for f in range(4):
        for g in range(f + 1, 4):
            cos = np.clip(-np.einsum("ij,ij->i", n[:, f], n[:, g]), -1.0, 1.0)
            smallest = np.minimum(smallest, np.arccos(cos))
    return np.degrees(smallest)


def tetrahedralize(surface, size, *, remesh_surface: bool = True) -> tuple[TetMesh, MeshQuality]:
    """Fill a closed surface with tetrahedra of about ``size`` (m, or "5mm"): a path to a surface
    file (anything :func:`pliant.load_surface_mesh` reads) or a SurfaceMesh, in metres. With
    ``remesh_surface`` (the default) the surface is remeshed at that size first; otherwise its own
    triangles are the tets' faces on the boundary. Returns the mesh and its quality report.

    Raises ValueError for a surface that cannot bound a solid (named), ImportError when Gmsh is not
    installed, RuntimeError when Gmsh fails (e.g. on a self-intersecting surface)."""
    h = parse_size(size)
    name = f"'{surface}'" if isinstance(surface, (str, os.PathLike)) else "the surface"
    mesh = load_surface_mesh(str(surface)) if isinstance(surface, (str, os.PathLike)) else surface
    if not isinstance(mesh, SurfaceMesh):
        raise TypeError(f"surface must be a file path or a SurfaceMesh, got {type(surface).__name__}")
    V, F = weld(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    check_closed_surface(V, F, name)
    volume = enclosed_volume(V, F)
    if volume < 0:  # inward-facing triangles: the same solid
        F = F[:, [0, 2, 1]]
        volume = -volume
    expected = volume / (h ** 3 / (6 * np.sqrt(2)))  # regular tets of edge h
    if expected > MAX_TETS:
        raise ValueError(f"size {h * 1e3:g} mm would make about {expected:.2g} tets in {name} "
                         f"({volume * 1e6:.3g} cm^3; at most {MAX_TETS:.0e}): choose a larger size")
    X, T = _run_gmsh(V, F, h, remesh_surface, name)
    # Gmsh's orientation convention may differ: pliant's tets have positive volume
    p = X[T]
    signed = np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
    T = np.where((signed < 0)[:, None], T[:, [0, 2, 1, 3]], T)
    tets = TetMesh(X, T)
    quality = MeshQuality(num_nodes=tets.num_nodes, num_tets=tets.num_tets,
                          min_dihedral_deg=float(min_dihedral_angles(X, T).min()),
                          volume=float(np.abs(signed).sum() / 6.0), enclosed_volume=volume,
                          surface_triangles=len(F))
    return tets, quality


def _run_gmsh(V: np.ndarray, F: np.ndarray, h: float, remesh: bool, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Gmsh in a child process: (points, tets) of the volume mesh, unused nodes dropped."""
    try:
        import gmsh  # noqa: F401  (only to say clearly that it is missing)
    except ImportError:
        raise ImportError("tetrahedralize needs Gmsh: pip install gmsh") from None
    with tempfile.TemporaryDirectory(prefix="pliant-mesh-") as tmp:
        inp, out = Path(tmp) / "surface.npz", Path(tmp) / "volume.npz"
        np.savez(inp, vertices=V, faces=F, size=h, remesh=remesh)
        try:
            r = subprocess.run([sys.executable, "-m", "pliant.tetrahedralize", str(inp), str(out)],
                               capture_output=True, text=True, timeout=MESHER_TIMEOUT)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"Gmsh did not finish meshing {name} within {MESHER_TIMEOUT:.0f} s") from None
        if r.returncode != 0 or not out.exists():
            lines = [line for line in (r.stderr + r.stdout).splitlines() if line.strip()]
            why = lines[-1] if lines else f"exit status {r.returncode}"
            raise RuntimeError(f"Gmsh could not fill {name} with tetrahedra (is the surface self-intersecting?): {why}")
        data = np.load(out)
        X, T = data["points"], data["tets"]
    if len(T) == 0:
        raise RuntimeError(f"Gmsh made no tetrahedra in {name}")
    used = np.unique(T)
    remap = np.full(len(X), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return np.ascontiguousarray(X[used]), np.ascontiguousarray(remap[T])


def _mesh_in_this_process(inp: str, out: str) -> None:
    """The child's side: read the surface, mesh it with Gmsh, write points and tets."""
    import gmsh

    data = np.load(inp)
    V, F, h, remesh = data["vertices"], data["faces"], float(data["size"]), bool(data["remesh"])
    gmsh.initialize(["-noenv"], interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("pliant")
        surface = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, surface, np.arange(1, len(V) + 1), V.reshape(-1))
        gmsh.model.mesh.addElementsByType(surface, 2, [], (F + 1).reshape(-1))
        if remesh:
            # split the surface at sharp edges (> 40 deg) into patches Gmsh can parametrize and remesh
            gmsh.model.mesh.classifySurfaces(np.radians(40.0), True, True, np.radians(180.0))
            gmsh.model.mesh.createGeometry()
        loop = gmsh.model.geo.addSurfaceLoop([tag for _, tag in gmsh.model.getEntities(2)])
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.25 * h)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 12)  # elements per 2 pi of curvature
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.optimize("Netgen")
        tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
        index[tags.astype(np.int64)] = np.arange(len(tags))
        _, node_tags = gmsh.model.mesh.getElementsByType(4)  # 4-node tetrahedra
        tets = index[np.asarray(node_tags, dtype=np.int64)].reshape(-1, 4)
        np.savez(out, points=np.asarray(coords, dtype=np.float64).reshape(-1, 3), tets=tets)
    finally:
        gmsh.finalize()


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m pliant.tetrahedralize SURFACE.npz VOLUME.npz (pliant's own use)")
    try:
        _mesh_in_this_process(sys.argv[1], sys.argv[2])
    except Exception as e:  # the parent reports the last line
        sys.exit(f"{type(e).__name__}: {e}")
