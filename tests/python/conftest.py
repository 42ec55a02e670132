import numpy as np
import pytest

import pliant


@pytest.fixture(scope="session")
def bar_mesh():
    return pliant.default_bar()


@pytest.fixture()
def held_bar(bar_mesh):
    """The default bar held over its last 2 cm at each end, as in ``pliant demo``."""
    body = pliant.ElasticBody(bar_mesh)
    ends = body.nodes_where(lambda X: np.abs(X[:, 0]) >= 0.14 - 1e-9)
    body.anchor(ends)
    return body


# --- bar meshes without node layers, for the centre-line target ----------------------------------
def jittered_bar(seed: int = 0, amplitude: float = 5e-4):
    """The default bar with its interior nodes (all but the end faces) shifted along the bar by
    uniform(-amplitude, amplitude) m: no node layer lies where it did."""
    bar = pliant.default_bar()
    X = bar.rest_positions.copy()
    inner = np.abs(X[:, 0]) < np.abs(X[:, 0]).max() - 1e-9
    X[inner, 0] += np.random.default_rng(seed).uniform(-amplitude, amplitude, int(inner.sum()))
    return pliant.mesh.TetMesh(X, bar.tets)


# run in a process of its own: Gmsh sets process-wide signal dispositions (SIGPIPE to its
# default, which would kill the test run at the next write to a closed socket)
_GMSH_BAR = """
import sys
import gmsh
import numpy as np
lo, hi, size, out = np.array(sys.argv[1:4], float), np.array(sys.argv[4:7], float), float(sys.argv[7]), sys.argv[8]
gmsh.initialize(["-noenv"], interruptible=False)
gmsh.option.setNumber("General.Terminal", 0)
gmsh.model.add("bar")
gmsh.model.occ.addBox(*lo, *(hi - lo))
gmsh.model.occ.synchronize()
gmsh.option.setNumber("Mesh.MeshSizeMax", size)
gmsh.option.setNumber("Mesh.MeshSizeMin", 0.5 * size)
gmsh.model.mesh.generate(3)
tags, coords, _ = gmsh.model.mesh.getNodes()
types, _, nodes = gmsh.model.mesh.getElements(3)
tets = np.asarray(nodes[list(types).index(4)], dtype=np.int64).reshape(-1, 4)  # type 4: 4-node tet
np.savez(out, tags=tags, coords=coords, tets=tets)
gmsh.finalize()
"""


def gmsh_bar(mesh_size: float = 0.008):
    """The default bar's box (320 x 30 x 30 mm, centred at the origin) meshed by Gmsh's Delaunay
    tetrahedralisation: an unstructured mesh with no node layers."""
    import subprocess
    import sys
    import tempfile

    pytest.importorskip("gmsh")
    box = pliant.default_bar()
    lo, hi = box.rest_positions.min(axis=0), box.rest_positions.max(axis=0)
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/bar.npz"
        subprocess.run([sys.executable, "-c", _GMSH_BAR, *(repr(float(v)) for v in (*lo, *hi, mesh_size)), out], check=True,
                       timeout=120)
        data = np.load(out)
        tags, coords, tets = data["tags"], data["coords"], data["tets"]
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    used = np.unique(tets)
    index[used] = np.arange(used.size)
    X = np.asarray(coords, dtype=np.float64).reshape(-1, 3)[np.searchsorted(tags, used)]
    return pliant.mesh.TetMesh(X, index[tets])
