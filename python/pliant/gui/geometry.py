"""Geometry for the GUI, independent of viser: the displayed surface of a tet mesh, picking a
node with a ray, Catmull-Rom curves through control points, rotations as quaternions."""

from __future__ import annotations

import numpy as np


class Surface:
    """The boundary triangles of a tet mesh over its boundary nodes only (what the browser draws).

    ``nodes`` (v,) are mesh node indices; ``faces`` (f, 3) index into ``nodes``.
    """

    def __init__(self, mesh) -> None:
        faces = np.asarray(mesh.boundary_faces(), dtype=np.int64).reshape(-1, 3)
        self.nodes, local = np.unique(faces, return_inverse=True)
        self.faces = local.reshape(-1, 3).astype(np.uint32)

    def vertices(self, positions: np.ndarray) -> np.ndarray:
        """(v, 3) float32 vertex positions from all node positions (n, 3)."""
        return np.ascontiguousarray(positions[self.nodes], dtype=np.float32)

    def pick(self, positions: np.ndarray, origin, direction) -> tuple[int, np.ndarray] | None:
        """The mesh node nearest to where a ray first hits the surface, with the hit point;
        None if the ray misses. ``positions`` (n, 3) are all node positions (m)."""
        o = np.asarray(origin, dtype=np.float64).reshape(3)
        d = np.asarray(direction, dtype=np.float64).reshape(3)
        norm = np.linalg.norm(d)
        if not (np.all(np.isfinite(o)) and np.isfinite(norm) and norm > 0):
            return None
        d = d / norm
        v = positions[self.nodes]
        a, b, c = v[self.faces[:, 0]], v[self.faces[:, 1]], v[self.faces[:, 2]]
        # Moller-Trumbore over all triangles at once
        e1, e2 = b - a, c - a
        p = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, p)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - a
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        w = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
        hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
        if not np.any(hit):
            return None
        f = int(np.flatnonzero(hit)[np.argmin(t[hit])])
        point = o + t[f] * d
        corners = self.faces[f]
        k = int(np.argmin(np.linalg.norm(v[corners] - point, axis=1)))
        return int(self.nodes[corners[k]]), point

    def nearest_node(self, positions: np.ndarray, point) -> int:
        """The surface node nearest to a world point."""
        v = positions[self.nodes]
        return int(self.nodes[np.argmin(np.linalg.norm(v - np.asarray(point, dtype=np.float64), axis=1))])


def catmull_rom(points, samples_per_segment: int = 16) -> np.ndarray:
    """A uniform Catmull-Rom curve through the control points (k, 3), k >= 2, sampled densely
    ((k - 1) * samples_per_segment + 1, 3); it passes through every control point. The end
    tangents come from reflected phantom points, so the curve does not overshoot its ends."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(P) < 2:
        raise ValueError("a curve needs at least 2 control points")
    ext = np.vstack([2 * P[0] - P[1], P, 2 * P[-1] - P[-2]])
    s = np.linspace(0.0, 1.0, samples_per_segment, endpoint=False)[:, None]
    out = []
    for i in range(len(P) - 1):
        p0, p1, p2, p3 = ext[i], ext[i + 1], ext[i + 2], ext[i + 3]
        out.append(0.5 * (2 * p1 + (p2 - p0) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s**2
                          + (3 * p1 - p0 - 3 * p2 + p3) * s**3))
    out.append(P[-1:])
    return np.vstack(out)


def wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, stable everywhere)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q)
