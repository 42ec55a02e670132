"""Collision spheres fitted to a robot's link meshes.

For each link, spheres are chosen so that

* the surface is covered: at least ``coverage`` (99 %) of the link's surface area lies within
  ``coverage_tolerance`` (5 mm) of some sphere, and
* no sphere reaches more than ``max_overshoot`` (10 mm) beyond the surface,

with as few spheres as a greedy set cover and a pruning pass find.

Why the overshoot bound holds by construction: a candidate sphere is centred at a point c inside
the mesh and has radius d(c) + max_overshoot, d(c) the distance from c to the surface. A sphere
point p outside the mesh is joined to c by a segment that crosses the surface at some s with
|c - s| >= d(c), so p is at most |p - s| <= r - d(c) = max_overshoot from the surface. The fit
keeps a small safety margin below that and :func:`measure_sphere_fit` checks it independently.

Surface areas are measured by uniform area-weighted samples; distances to the surface are exact
point-triangle distances over the triangles near a point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path

import itertools

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from .mesh import closest_points_on_triangles

__all__ = [
    "SphereFit",
    "LinkSphereFit",
    "RobotSphereFit",
    "TriangleSurface",
    "fit_spheres",
    "measure_sphere_fit",
    "link_surface",
    "fit_robot_spheres",
]


class TriangleSurface:
    """A triangle mesh with what the fit needs: area-weighted sampling, exact distances and an
    inside/outside test (from the normal of the closest triangle; the mesh need not be welded)."""

    def __init__(self, vertices, faces) -> None:
        V = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(F) == 0:
            raise ValueError("the mesh has no triangles")
        if F.min() < 0 or F.max() >= len(V):
            raise ValueError(f"face indices outside [0, {len(V)})")
        if not np.all(np.isfinite(V)):
            raise ValueError("the mesh has NaN or infinite vertices")
        self.a, self.b, self.c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        cross = np.cross(self.b - self.a, self.c - self.a)
        twice_area = np.linalg.norm(cross, axis=1)
        keep = twice_area > 1e-14
        self.a, self.b, self.c, cross, twice_area = self.a[keep], self.b[keep], self.c[keep], cross[keep], twice_area[keep]
        if len(self.a) == 0:
            raise ValueError("every triangle of the mesh is degenerate")
        self.normals = cross / twice_area[:, None]
        # outward normals: a closed mesh wound inside-out has negative signed volume
        self._orientation = 1.0
        if np.einsum("ij,ij->", self.a, cross) < 0.0:
            self.normals = -self.normals
            self._orientation = -1.0
        self.areas = 0.5 * twice_area
        self.area = float(self.areas.sum())
        self.lower = np.minimum.reduce([self.a.min(0), self.b.min(0), self.c.min(0)])
        self.upper = np.maximum.reduce([self.a.max(0), self.b.max(0), self.c.max(0)])
        self._soup_vertices = np.ascontiguousarray(np.stack([self.a, self.b, self.c], axis=1).reshape(-1, 3))
        self._soup_faces = np.arange(3 * len(self.a), dtype=np.int64).reshape(-1, 3)
        self._build_samples()

    def _build_samples(self) -> None:
        # points on every triangle (corners, points along the edges at most 2 mm apart, and area
        # samples); the triangles of a point's nearest samples hold its closest surface point
        rng = np.random.default_rng(12345)
        pts, tri = [self.a, self.b, self.c], [np.arange(len(self.a))] * 3
        for p, q in ((self.a, self.b), (self.b, self.c), (self.c, self.a)):
            steps = np.maximum(1, np.ceil(np.linalg.norm(q - p, axis=1) / 0.002).astype(int))
            owner = np.repeat(np.arange(len(p)), steps)
            t = (np.arange(len(owner)) - np.repeat(np.cumsum(steps) - steps, steps) + 0.5) / np.repeat(steps, steps)
            pts.append(p[owner] + t[:, None] * (q - p)[owner])
            tri.append(owner)
        n_area = int(np.clip(self.area / 4e-6, 1000, 200000))
        area_pts, _, area_tri = self._sample(n_area, rng)
        pts.append(area_pts)
        tri.append(area_tri)
        self._sample_tri = np.concatenate(tri)
        self._tree = cKDTree(np.vstack(pts))

    def _sample(self, n: int, rng: np.random.Generator):
        tri = rng.choice(len(self.areas), size=n, p=self.areas / self.area)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        p = self.a[tri] + u[:, None] * (self.b[tri] - self.a[tri]) + v[:, None] * (self.c[tri] - self.a[tri])
        return p, self.normals[tri], tri

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n points uniformly distributed over the area, with the normals of their triangles."""
        p, normals, _ = self._sample(n, rng)
        return p, normals

    def distance(self, points, neighbours: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the surface, a quick guess whether the point is outside) for (m, 3)
        points: exact over the triangles of the point's nearest surface samples. The guess comes
        from the closest triangle's normal and is wrong inside nested shells; :meth:`inside`
        decides."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        dist, outside = np.empty(len(P)), np.empty(len(P), dtype=bool)
        for lo in range(0, len(P), 4096):
            chunk = P[lo:lo + 4096]
            _, idx = self._tree.query(chunk, k=neighbours)
            dist[lo:lo + 4096], outside[lo:lo + 4096] = self._closest(chunk, self._sample_tri[idx])
        return dist, outside

    def inside(self, points) -> np.ndarray:
        """Whether each point is inside the surface: generalized winding number > 1/2 (robust to
        nested shells, duplicate and unwelded triangles)."""
        from .mesh import winding_numbers

        P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return self._orientation * winding_numbers(self._soup_vertices, self._soup_faces, P) > 0.5

    def _closest(self, P, idx):
        a, b, c = self.a[idx], self.b[idx], self.c[idx]
        q = closest_points_on_triangles(P[:, None, :], a, b, c)
        diff = P[:, None, :] - q
        d = np.linalg.norm(diff, axis=2)
        best = d.min(axis=1)
        # among the closest triangles (ties at edges and corners), the one whose plane the point is
        # farthest from decides the side (the pseudo-normal idea)
        height = np.einsum("mkj,mkj->mk", diff, self.normals[idx])
        tie = d <= best[:, None] * (1.0 + 1e-9) + 1e-15
        pick = np.argmax(np.where(tie, np.abs(height), -1.0), axis=1)
        outside = height[np.arange(len(P)), pick] > 0.0
        return best, outside


@dataclass
class SphereFit:
    """Spheres of one mesh (in the mesh's frame) and how well they fit it."""

    centers: np.ndarray  #: (k, 3) m
    radii: np.ndarray  #: (k,) m
    coverage: float  #: fraction of the surface area within coverage_tolerance of a sphere
    max_overshoot: float  #: largest distance of a sphere point outside the mesh from the surface (m)
    max_gap: float  #: largest distance of a surface sample from the spheres (m; 0 when inside one)

    @property
    def count(self) -> int:
        return len(self.radii)


def measure_sphere_fit(surface: TriangleSurface, centers, radii, coverage_tolerance: float = 0.005,
                       samples: int = 20000, sphere_points: int = 400, seed: int = 1) -> SphereFit:
    """Coverage and overshoot of given spheres on a surface, measured with ``samples`` fresh area
    samples and ``sphere_points`` points on each sphere (independent of the fit's own samples)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    rng = np.random.default_rng(seed)
    p, _ = surface.sample(samples, rng)
    if len(radii) == 0:
        return SphereFit(centers, radii, 0.0, 0.0, float("inf"))
    gap = np.full(len(p), np.inf)
    for c, r in zip(centers, radii):
        gap = np.minimum(gap, np.linalg.norm(p - c, axis=1) - r)
    coverage = float(np.mean(gap <= coverage_tolerance))
    overshoot = float(np.max(sphere_overshoots(surface, centers, radii, sphere_points)))
    return SphereFit(centers, radii, coverage, overshoot, float(max(0.0, gap.max())))


def sphere_overshoots(surface: TriangleSurface, centers, radii, sphere_points: int = 400) -> np.ndarray:
    """Per sphere, the largest distance from the surface of its points outside the mesh (m; 0 for
    a sphere inside), over ``sphere_points`` points spread on the sphere."""
    unit = _fibonacci_sphere(sphere_points)
    out = np.zeros(len(radii))
    for i, (c, r) in enumerate(zip(centers, radii)):
        P = c + r * unit
        d, maybe_outside = surface.distance(P)
        # the quick side test only narrows the search: candidates from the farthest down, until
        # the winding number confirms one outside
        order = np.argsort(-np.where(maybe_outside, d, -1.0))
        order = order[maybe_outside[order]]
        for lo in range(0, len(order), 32):
            batch = order[lo:lo + 32]
            really = ~surface.inside(P[batch])
            if np.any(really):
                out[i] = float(d[batch][really].max())
                break
    return out


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    s = np.sqrt(1.0 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def fit_spheres(surface: TriangleSurface, coverage: float = 0.99, coverage_tolerance: float = 0.005,
                max_overshoot: float = 0.010, seed: int = 0) -> SphereFit:
    """Fit spheres to one closed surface (see the module docstring). Returns the spheres with
    their coverage and overshoot measured by :func:`measure_sphere_fit` on fresh samples."""
    if not 0.0 < coverage <= 1.0:
        raise ValueError(f"coverage must be in (0, 1], got {coverage}")
    if not (coverage_tolerance >= 0.0 and max_overshoot > 0.0):
        raise ValueError("coverage_tolerance must be >= 0 and max_overshoot > 0 (m)")
    rng = np.random.default_rng(seed)
    # the fit aims a little above the asked coverage and below the asked overshoot, so that the
    # independent measurement (other samples) meets both
    aim = min(1.0, coverage + 0.5 * (1.0 - coverage))
    reach = 0.95 * max_overshoot
    # fit samples: about one per 4 mm^2, within [4000, 30000]
    n_fit = int(np.clip(surface.area / 16e-6, 4000, 30000))
    points, normals = surface.sample(n_fit, rng)
    centers, radii = _candidates(surface, points, normals, reach, rng)
    if len(radii) == 0:
        raise ValueError("no point inside the mesh was found (is it a closed surface?)")
    # which fit samples each candidate covers, as a sparse (candidates x samples) matrix
    hits = cKDTree(points).query_ball_point(centers, radii + coverage_tolerance, return_sorted=False)
    counts = np.fromiter(map(len, hits), dtype=np.int64, count=len(hits))
    indices = np.fromiter(itertools.chain.from_iterable(hits), dtype=np.int64, count=int(counts.sum()))
    indptr = np.concatenate([[0], np.cumsum(counts)])
    cover = sparse.csr_matrix((np.ones(len(indices), dtype=np.int32), indices, indptr), shape=(len(radii), n_fit))
    reachable = int(np.count_nonzero(np.asarray(cover.sum(axis=0)).ravel()))
    for _ in range(4):
        needed = min(reachable, int(np.ceil(aim * n_fit)))
        chosen = _prune(cover, _greedy_cover(cover, needed), needed)
        fit = measure_sphere_fit(surface, centers[chosen], radii[chosen], coverage_tolerance, seed=seed + 1)
        if fit.coverage >= coverage or needed == reachable:
            break
        # the fit samples met the aim but fresh ones fall short (thin features): aim higher
        aim = min(1.0, aim + (coverage - fit.coverage) + 0.25 * (1.0 - coverage))
    return fit


def _candidates(surface: TriangleSurface, points, normals, reach: float, rng):
    """Sphere candidates: centres inside the mesh (a grid and points pushed in along the inward
    normal), each with radius distance-to-surface + reach."""
    extent = surface.upper - surface.lower
    spacing = max(float(np.prod(extent) / 6000.0) ** (1.0 / 3.0), 1e-3)
    axes = [np.arange(lo + 0.5 * spacing, hi, spacing) for lo, hi in zip(surface.lower, surface.upper)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # one pushed-in column of candidates per ~(15 mm)^2 of surface
    n_push = int(np.clip(surface.area / 2.25e-4, 800, 8000))
    pick = rng.choice(len(points), size=min(len(points), n_push), replace=False)
    depths = np.array([0.002, 0.004, 0.007, 0.011, 0.016, 0.024, 0.035, 0.05, 0.07])
    pushed = (points[pick, None, :] - depths[None, :, None] * normals[pick, None, :]).reshape(-1, 3)
    c = np.vstack([grid, pushed])
    d, outside = surface.distance(c)
    keep = ~outside & (d > 5e-4)
    c, d = c[keep], d[keep]
    keep = surface.inside(c)  # the quick test is fooled by nested shells
    return c[keep], d[keep] + reach


def _greedy_cover(cover: sparse.csr_matrix, needed: int) -> list[int]:
    by_point = cover.tocsc()
    gain = np.asarray(cover.sum(axis=1)).ravel().astype(np.int64)
    covered = np.zeros(cover.shape[1], dtype=bool)
    chosen: list[int] = []
    n_covered = 0
    while n_covered < needed:
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break  # the candidates cannot cover more: report the coverage reached
        chosen.append(best)
        pts = cover.indices[cover.indptr[best]:cover.indptr[best + 1]]
        new = pts[~covered[pts]]
        covered[new] = True
        n_covered += len(new)
        # every candidate loses the points just covered
        gain -= np.asarray(by_point[:, new].sum(axis=1)).ravel()
    return chosen


def _prune(cover: sparse.csr_matrix, chosen: list[int], needed: int) -> list[int]:
    """Drop spheres, the least useful first, while the coverage stays at `needed` points."""
    sub = cover[chosen]
    count = np.asarray(sub.sum(axis=0)).ravel()
    keep = list(chosen)
    for s in sorted(chosen, key=lambda s: cover.indptr[s + 1] - cover.indptr[s]):
        pts = cover.indices[cover.indptr[s]:cover.indptr[s + 1]]
        lost = int(np.sum(count[pts] == 1))
        if np.count_nonzero(count) - lost >= needed:
            count[pts] -= 1
            keep.remove(s)
    return keep


# --- robots ------------------------------------------------------------------------------------

@dataclass
class LinkSphereFit:
    """The spheres of one link (link frame) and the mesh files they were fitted to."""

    link: str
    fit: SphereFit
    meshes: list[str] = field(default_factory=list)


@dataclass
class RobotSphereFit:
    """Fitted spheres of every link that has geometry."""

    robot: str
    links: list[LinkSphereFit]
    coverage: float
    coverage_tolerance: float
    max_overshoot: float

    @property
    def count(self) -> int:
        return sum(lf.fit.count for lf in self.links)

    def sphere_file_text(self, header: str = "", ignore: list[tuple[str, str]] | None = None) -> str:
        """The spheres in pliant's collision-sphere file format (``sphere <link> x y z r``), after
        ``header`` (as comments) and ``ignore <link_a> <link_b>`` lines for the given pairs."""
        lines = [f"# {line}".rstrip() for line in header.splitlines()]
        lines += [f"ignore {a} {b}" for a, b in (ignore or [])]
        lines += [f"# collision spheres of robot {self.robot!r} fitted by pliant.sphere_fitting: >= "
                  f"{100 * self.coverage:g} % of each link's surface within {1000 * self.coverage_tolerance:g} mm of its "
                  f"spheres, no sphere more than {1000 * self.max_overshoot:g} mm beyond the surface; {self.count} spheres",
                  "# per link: spheres, measured coverage, measured largest overshoot (20000 surface samples, "
                  "400 points per sphere)"]
        for lf in self.links:
            lines += ["", f"# {lf.link}: {lf.fit.count} spheres, coverage {100 * lf.fit.coverage:.2f} %, "
                      f"overshoot {1000 * lf.fit.max_overshoot:.1f} mm"]
            lines += [f"sphere {lf.link} {c[0]: .5f} {c[1]: .5f} {c[2]: .5f} {r:.5f}"
                      for c, r in zip(lf.fit.centers, lf.fit.radii)]
        return "\n".join(lines) + "\n"

    def write(self, path: str | PathLike, header: str = "", ignore: list[tuple[str, str]] | None = None) -> None:
        Path(path).write_text(self.sphere_file_text(header, ignore))


def link_surface(model, link: int, urdf_path: str | PathLike | None, geometry: str = "collision"):
    """The link's geometry (``collision`` or ``visual`` shapes; the other kind where a link has
    none or its files are missing) as one TriangleSurface in the link frame, and the mesh files
    used; (None, []) for a link without geometry. Boxes, cylinders and spheres are meshed."""
    from .mesh import load_surface_mesh
    from .mesh_paths import resolve_mesh_path

    if geometry not in ("collision", "visual"):
        raise ValueError(f"geometry must be 'collision' or 'visual', got {geometry!r}")
    lk = model.links[link]
    kinds = [lk.collisions, lk.visuals] if geometry == "collision" else [lk.visuals, lk.collisions]
    for shapes in kinds:
        parts, files = [], []
        try:
            for s in shapes:
                if s.kind == s.Kind.MESH:
                    path = resolve_mesh_path(s.mesh_path, urdf_path)
                    m = load_surface_mesh(str(path))
                    V, F = np.asarray(m.vertices) * np.asarray(s.mesh_scale), np.asarray(m.faces)
                    files.append(str(path))
                else:
                    V, F = _primitive_mesh(s)
                T = np.asarray(s.origin)
                parts.append((V @ T[:3, :3].T + T[:3, 3], F))
        except FileNotFoundError:
            continue
        if parts:
            offsets = np.cumsum([0] + [len(V) for V, _ in parts[:-1]])
            V = np.vstack([V for V, _ in parts])
            F = np.vstack([F + o for (_, F), o in zip(parts, offsets)])
            return TriangleSurface(V, F), files
    return None, []


def _primitive_mesh(shape):
    """Closed, outward-wound triangle mesh of a box, cylinder or sphere VisualShape."""
    size = np.asarray(shape.size)
    if shape.kind == shape.Kind.BOX:
        corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * size
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        F = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
        return corners, F
    n = 48
    if shape.kind == shape.Kind.CYLINDER:
        r, h = size[0], size[2]
        t = 2 * np.pi * np.arange(n) / n
        ring = np.column_stack([r * np.cos(t), r * np.sin(t)])
        V = np.vstack([np.column_stack([ring, np.full(n, -h / 2)]), np.column_stack([ring, np.full(n, h / 2)]),
                       [[0, 0, -h / 2], [0, 0, h / 2]]])
        F = []
        for i in range(n):
            j = (i + 1) % n
            F += [(i, j, n + j), (i, n + j, n + i), (2 * n, j, i), (2 * n + 1, n + i, n + j)]
        return V, np.array(F)
    # sphere: an icosphere-like UV sphere
    r = size[0]
    lat = np.linspace(0, np.pi, n // 2 + 1)[1:-1]
    lon = 2 * np.pi * np.arange(n) / n
    V = [[0, 0, r]] + [[r * np.sin(a) * np.cos(b), r * np.sin(a) * np.sin(b), r * np.cos(a)] for a in lat for b in lon]
    V.append([0, 0, -r])
    rings, F = len(lat), []
    for j in range(n):
        F.append((0, 1 + j, 1 + (j + 1) % n))
        F.append((1 + rings * n, 1 + (rings - 1) * n + (j + 1) % n, 1 + (rings - 1) * n + j))
    for i in range(rings - 1):
        for j in range(n):
            a, b = 1 + i * n + j, 1 + i * n + (j + 1) % n
            F += [(a, a + n, b), (b, a + n, b + n)]
    return np.array(V), np.array(F)


def fit_robot_spheres(urdf: str | PathLike, geometry: str = "collision", coverage: float = 0.99,
                      coverage_tolerance: float = 0.005, max_overshoot: float = 0.010, seed: int = 0,
                      progress=None) -> RobotSphereFit:
    """Fit spheres to every link of a URDF file that has geometry (``collision`` meshes by
    default, ``visual`` ones on request; either falls back to the other). Links sharing a mesh
    file and shape are fitted once. ``progress(link, fit)`` is called after each link."""
    from ._core import kinematics as _kin

    model = _kin.load_urdf_file(str(urdf))
    links: list[LinkSphereFit] = []
    cache: dict[tuple, SphereFit] = {}
    for i, name in enumerate(model.link_names()):
        surface, files = link_surface(model, i, urdf, geometry)
        if surface is None:
            continue
        key = (tuple(files), surface.area, tuple(np.round(surface.lower, 9)), tuple(np.round(surface.upper, 9)))
        if key not in cache:
            cache[key] = fit_spheres(surface, coverage, coverage_tolerance, max_overshoot, seed)
        lf = LinkSphereFit(name, cache[key], files)
        links.append(lf)
        if progress is not None:
            progress(lf)
    if not links:
        raise ValueError(f"{urdf}: no link has collision or visual geometry to fit spheres to")
    return RobotSphereFit(model.name, links, coverage, coverage_tolerance, max_overshoot)
