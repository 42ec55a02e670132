"""Tests for pliant.io: reading and writing tetrahedral meshes (.msh, .vtu, .mesh)."""

from __future__ import annotations

import base64
import itertools
import lzma
import pickle
import re
import struct
import zlib
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from pliant import io as pio

SUFFIXES = [".msh", ".vtu", ".mesh"]


# --------------------------------------------------------------------------
# Meshes built for the tests


def cube_mesh() -> tuple[np.ndarray, np.ndarray]:
    """Unit-ish cube (edge 0.1 m, with awkward floats) split into 5 tets."""
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64)
    points = corners * 0.1 + np.array([1 / 3, -2 / 7, 1e-17])
    tets = np.array([[0, 1, 2, 4], [3, 2, 1, 7], [5, 1, 4, 7], [6, 2, 7, 4], [1, 2, 4, 7]], dtype=np.int64)
    return points, tets


def grid_mesh(n: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n+1)^3 jittered grid points, each of the n^3 cubes split into 6 tets."""
    rng = np.random.default_rng(seed)
    axis = np.arange(n + 1)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    points = grid * 0.01 + rng.uniform(-1e-3, 1e-3, size=grid.shape)
    # Special values that a lossy float format would not reproduce.
    points[0] = [-0.0, 5e-324, 1e300]

    def index(i: int, j: int, k: int) -> int:
        return (i * (n + 1) + j) * (n + 1) + k

    # Kuhn split: one tet per monotone path from corner (0,0,0) to (1,1,1).
    tets = []
    for cube in np.ndindex(n, n, n):
        for order in itertools.permutations(range(3)):
            corner = list(cube)
            tet = [index(*corner)]
            for step in order:
                corner[step] += 1
                tet.append(index(*corner))
            tets.append(tet)
    return points, np.array(tets, dtype=np.int64)


def write_text(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def expect_error(path: Path, line: int | None, *fragments: str) -> None:
    """Reading ``path`` must raise MeshFormatError at ``line`` naming ``fragments``."""
    with pytest.raises(pio.MeshFormatError) as info:
        pio.read_tet_mesh(path)
    error = info.value
    assert error.line == line, str(error)
    assert error.path == str(path)
    prefix = f"{path}:{line}: " if line is not None else f"{path}: "
    assert str(error).startswith(prefix), str(error)
    for fragment in fragments:
        assert fragment in str(error), str(error)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


# --------------------------------------------------------------------------
# Round trips


def test_round_trip_msh_with_data(tmp_path: Path) -> None:
    points, tets = grid_mesh()
    velocity = points[:, ::-1] * 3.7
    temperature = np.linspace(0, 1, len(points))
    stress = np.arange(len(tets) * 9, dtype=np.float64).reshape(-1, 9) / 7
    path = tmp_path / "grid.msh"
    pio.write_msh(path, points, tets, {"velocity": velocity, "T": temperature}, {"stress": stress})
    mesh = pio.read_msh(path)
    assert same_bits(mesh.points, points)
    assert same_bits(mesh.tets, tets)
    assert mesh.points.flags.c_contiguous and mesh.tets.flags.c_contiguous
    assert same_bits(mesh.point_data["velocity"], velocity)
    assert same_bits(mesh.point_data["T"], temperature)
    assert same_bits(mesh.cell_data["stress"], stress)
    np.testing.assert_array_equal(mesh.cell_data["gmsh:physical"], 0)
    np.testing.assert_array_equal(mesh.cell_data["gmsh:entity"], 1)


def test_round_trip_msh_physical_groups_keep_tet_order(tmp_path: Path) -> None:
    points, tets = cube_mesh()
    entity = np.array([2, 2, 1, 1, 2])
    physical = np.array([5, 5, 0, 0, 5])
    path = tmp_path / "groups.msh"
    pio.write_msh(path, points, tets, cell_data={"gmsh:entity": entity, "gmsh:physical": physical})
    mesh = pio.read_msh(path)
    np.testing.assert_array_equal(mesh.tets, tets)
    np.testing.assert_array_equal(mesh.cell_data["gmsh:entity"], entity)
    np.testing.assert_array_equal(mesh.cell_data["gmsh:physical"], physical)


def test_msh_physical_only_creates_one_volume_per_group(tmp_path: Path) -> None:
    points, tets = cube_mesh()
    path = tmp_path / "phys.msh"
    pio.write_msh(path, points, tets, cell_data={"gmsh:physical": np.array([9, 4, 4, 9, 9])})
    mesh = pio.read_msh(path)
    np.testing.assert_array_equal(mesh.cell_data["gmsh:physical"], [9, 4, 4, 9, 9])
    np.testing.assert_array_equal(mesh.cell_data["gmsh:entity"], [2, 1, 1, 2, 2])


def test_round_trip_vtu_keeps_dtypes(tmp_path: Path) -> None:
    points, tets = grid_mesh()
    rng = np.random.default_rng(1)
    point_data = {
        "displacement": rng.standard_normal((len(points), 3)).astype(np.float32),
        "label": np.arange(len(points), dtype=np.int32),
        "fixed": np.arange(len(points)) % 2 == 0,
    }
    cell_data = {
        "youngs_modulus": rng.uniform(1e3, 1e6, len(tets)),
        "pair": np.arange(2 * len(tets), dtype=np.int64).reshape(-1, 2),
        "material": np.arange(len(tets), dtype=np.uint8),
    }
    path = tmp_path / "grid.vtu"
    pio.write_vtu(path, points, tets, point_data, cell_data)
    mesh = pio.read_vtu(path)
    assert same_bits(mesh.points, points)
    assert same_bits(mesh.tets, tets)
    assert same_bits(mesh.point_data["displacement"], point_data["displacement"])
    assert same_bits(mesh.point_data["label"], point_data["label"])
    assert same_bits(mesh.point_data["fixed"], point_data["fixed"].astype(np.uint8))
    for name, values in cell_data.items():
        assert same_bits(mesh.cell_data[name], values), name


def test_round_trip_medit_with_refs(tmp_path: Path) -> None:
    points, tets = grid_mesh()
    vertex_ref = np.arange(len(points)) % 3
    tet_ref = np.arange(len(tets)) % 4 + 10
    path = tmp_path / "grid.mesh"
    pio.write_medit(path, points, tets, {"medit:ref": vertex_ref}, {"medit:ref": tet_ref})
    mesh = pio.read_medit(path)
    assert same_bits(mesh.points, points)
    assert same_bits(mesh.tets, tets)
    np.testing.assert_array_equal(mesh.point_data["medit:ref"], vertex_ref)
    np.testing.assert_array_equal(mesh.cell_data["medit:ref"], tet_ref)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_dispatch_round_trip(tmp_path: Path, suffix: str) -> None:
    points, tets = cube_mesh()
    path = tmp_path / f"cube{suffix.upper()}"  # suffix matching ignores case
    pio.write_tet_mesh(path, points.tolist(), tets.astype(np.int32))
    mesh = pio.read_tet_mesh(path)
    assert isinstance(mesh, pio.TetMeshData)
    assert same_bits(mesh.points, points)
    assert same_bits(mesh.tets, tets)


def test_written_msh_has_exact_v41_block_headers(tmp_path: Path) -> None:
    points, tets = cube_mesh()
    path = tmp_path / "cube.msh"
    pio.write_msh(path, points, tets)
    lines = path.read_text().splitlines()
    assert lines[:3] == ["$MeshFormat", "4.1 0 8", "$EndMeshFormat"]
    nodes = lines.index("$Nodes")
    # numBlocks numNodes minTag maxTag; then entityDim entityTag parametric numNodesInBlock
    assert lines[nodes + 1 : nodes + 3] == ["1 8 1 8", "3 1 0 8"]
    assert lines[nodes + 3 : nodes + 11] == [str(t) for t in range(1, 9)]
    elements = lines.index("$Elements")
    assert lines[elements + 1 : elements + 4] == ["1 5 1 5", "3 1 4 5", "1 1 2 3 5"]
    assert lines[-1] == "$EndElements"


def test_written_vtu_is_paraview_style_xml(tmp_path: Path) -> None:
    points, tets = cube_mesh()
    path = tmp_path / "cube.vtu"
    pio.write_vtu(path, points, tets, {"u": points}, {"id": np.arange(5)})
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid"
    piece = root.find("UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == "8" and piece.get("NumberOfCells") == "5"
    arrays = {a.get("Name"): a for a in piece.iter("DataArray")}
    assert arrays["u"].get("NumberOfComponents") == "3"
    assert arrays["id"].get("type") == "Int64"
    assert arrays["types"].get("type") == "UInt8"
    assert arrays["types"].text.split() == ["10"] * 5
    assert arrays["offsets"].text.split() == ["4", "8", "12", "16", "20"]
    assert all(a.get("format") == "ascii" for a in arrays.values())


# --------------------------------------------------------------------------
# Hand-written files

GMSH41_MIXED = """\
$MeshFormat
4.1 0 8
$EndMeshFormat
$PhysicalNames
1
3 7 "solid"
$EndPhysicalNames
$Entities
1 0 1 1
1 0 0 0 0
1 0 0 0 1 1 0 0 0
2 0 0 0 1 1 1 1 7 0
$EndEntities
$Nodes
2 5 10 55
0 1 0 1
10
0 0 0
3 2 0 4
20
30
40
55
1 0 0
0 1 0
0 0 1
1 1 1
$EndNodes
$Elements
3 4 1 4
0 1 15 1
1 10
2 1 2 1
2 10 20 30
3 2 4 2
3 10 20 30 40
4 20 30 40 55
$EndElements
$Comments
anything, even $ signs
$EndComments
$ElementData
1
"pressure"
1
0.0
3
0
1
3
2 9.5
3 1.5
4 2.5
$EndElementData
"""


def test_read_msh41_sparse_tags_and_mixed_elements(tmp_path: Path) -> None:
    mesh = pio.read_tet_mesh(write_text(tmp_path, "mixed.msh", GMSH41_MIXED))
    np.testing.assert_array_equal(mesh.points, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3], [1, 2, 3, 4]])
    assert mesh.tets.dtype == np.int64 and mesh.points.dtype == np.float64
    np.testing.assert_array_equal(mesh.cell_data["gmsh:physical"], [7, 7])
    np.testing.assert_array_equal(mesh.cell_data["gmsh:entity"], [2, 2])
    # The value for element 2 (a triangle) is dropped.
    np.testing.assert_array_equal(mesh.cell_data["pressure"], [1.5, 2.5])


GMSH22_MIXED = """\
$MeshFormat
2.2 0 8
$EndMeshFormat
$Nodes
5
3 0 0 0
7 1 0 0
8 0 1 0
12 0 0 1
100 1 1 1
$EndNodes
$Elements
4
1 15 2 0 1 3
2 1 2 0 1 3 7
3 4 2 5 1 3 7 8 12
4 4 2 6 2 7 8 12 100
$EndElements
$NodeData
1
"T"
1
0.0
3
0
1
4
3 10
7 20
8 30
100 50
$EndNodeData
"""


def test_read_msh22_sparse_tags_tags_and_node_data(tmp_path: Path) -> None:
    mesh = pio.read_tet_mesh(write_text(tmp_path, "old.msh", GMSH22_MIXED))
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3], [1, 2, 3, 4]])
    np.testing.assert_array_equal(mesh.points[4], [1, 1, 1])
    np.testing.assert_array_equal(mesh.cell_data["gmsh:physical"], [5, 6])
    np.testing.assert_array_equal(mesh.cell_data["gmsh:entity"], [1, 2])
    # Node 12 has no value in the block: NaN.
    np.testing.assert_array_equal(mesh.point_data["T"], [10, 20, 30, np.nan, 50])


def test_read_msh40(tmp_path: Path) -> None:
    text = """\
$MeshFormat
4 0 8
$EndMeshFormat
$Nodes
1 4
1 3 0 4
5 0 0 0
6 1 0 0
7 0 1 0
9 0 0 1
$EndNodes
$Elements
1 1
1 3 4 1
1 5 6 7 9
$EndElements
"""
    mesh = pio.read_msh(write_text(tmp_path, "v40.msh", text))
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3]])
    np.testing.assert_array_equal(mesh.points, np.vstack([np.zeros(3), np.eye(3)]))


# Five points and three cells (a triangle, then two tets) for the VTU files.
VTU_POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=np.float64)
VTU_CONNECTIVITY = np.array([0, 1, 2, 0, 1, 2, 3, 1, 2, 3, 4], dtype=np.int64)
VTU_OFFSETS = np.array([3, 7, 11], dtype=np.int64)
VTU_TYPES = np.array([5, 10, 10], dtype=np.uint8)
VTU_CELL_IDS = np.array([100, 200, 300], dtype=np.int32)


def vtu_binary(
    header: str = "UInt32",
    block_size: int | None = None,
    big_endian: bool = False,
    joint: bool = False,
    points_dtype: str = "Float64",
    compressor: str = "zlib",
) -> str:
    """A .vtu with base64 binary DataArrays, compressed ("zlib" or "lzma") in
    blocks of ``block_size`` bytes when given. ``joint`` encodes header and
    data in one base64 run instead of VTK's two."""
    order = ">" if big_endian else "<"
    header_format = order + ("I" if header == "UInt32" else "Q")

    def encode(values: np.ndarray) -> str:
        data = values.astype(values.dtype.newbyteorder(order)).tobytes()
        if block_size is None:
            head = struct.pack(header_format, len(data))
            body = data
        else:
            blocks = [data[i : i + block_size] for i in range(0, len(data), block_size)]
            compress = zlib.compress if compressor == "zlib" else lzma.compress
            compressed = [compress(b) for b in blocks]
            last = len(blocks[-1]) if len(blocks[-1]) != block_size else 0
            fields = [len(blocks), block_size, last, *map(len, compressed)]
            head = b"".join(struct.pack(header_format, f) for f in fields)
            body = b"".join(compressed)
        if joint:
            return base64.b64encode(head + body).decode()
        return base64.b64encode(head).decode() + base64.b64encode(body).decode()

    points = VTU_POINTS.astype(np.float32 if points_dtype == "Float32" else np.float64)
    name = {"zlib": "vtkZLibDataCompressor", "lzma": "vtkLZMADataCompressor"}[compressor]
    attribute = f' compressor="{name}"' if block_size else ""
    byte_order = "BigEndian" if big_endian else "LittleEndian"
    return f"""<?xml version="1.0"?>
<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{byte_order}" header_type="{header}"{attribute}>
  <UnstructuredGrid>
    <Piece NumberOfPoints="5" NumberOfCells="3">
      <CellData>
        <DataArray type="Int32" Name="id" format="binary">
          {encode(VTU_CELL_IDS)}
        </DataArray>
      </CellData>
      <Points>
        <DataArray type="{points_dtype}" NumberOfComponents="3" format="binary">{encode(points)}</DataArray>
      </Points>
      <Cells>
        <DataArray type="Int64" Name="connectivity" format="binary">{encode(VTU_CONNECTIVITY)}</DataArray>
        <DataArray type="Int64" Name="offsets" format="binary">{encode(VTU_OFFSETS)}</DataArray>
        <DataArray type="UInt8" Name="types" format="binary">{encode(VTU_TYPES)}</DataArray>
      </Cells>
    </Piece>
  </UnstructuredGrid>
</VTKFile>
"""


def check_vtu_mixed(mesh: pio.TetMeshData) -> None:
    np.testing.assert_array_equal(mesh.points, VTU_POINTS)
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3], [1, 2, 3, 4]])
    assert mesh.points.dtype == np.float64 and mesh.tets.dtype == np.int64
    # Cell data is filtered to the tets: the triangle's 100 is dropped.
    assert mesh.cell_data["id"].dtype == np.int32
    np.testing.assert_array_equal(mesh.cell_data["id"], [200, 300])


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"header": "UInt64"},
        {"joint": True},
        {"big_endian": True, "points_dtype": "Float32"},
        {"block_size": 16},  # several zlib blocks, the last one partial
        {"block_size": 8, "header": "UInt64"},  # last block full: last_block_size 0
        {"block_size": 16, "big_endian": True, "joint": True},
        {"block_size": 24, "compressor": "lzma"},
    ],
    ids=[
        "uint32",
        "uint64",
        "joint-base64",
        "big-endian-float32",
        "zlib",
        "zlib-uint64-full-blocks",
        "zlib-big-joint",
        "lzma",
    ],
)
def test_read_vtu_binary(tmp_path: Path, options: dict) -> None:
    check_vtu_mixed(pio.read_vtu(write_text(tmp_path, "bin.vtu", vtu_binary(**options))))


@pytest.mark.parametrize("encoding", ["raw", "base64"])
def test_read_vtu_appended(tmp_path: Path, encoding: str) -> None:
    arrays = [
        ("Float64", "", VTU_POINTS),
        ("Int64", "connectivity", VTU_CONNECTIVITY),
        ("Int64", "offsets", VTU_OFFSETS),
        ("UInt8", "types", VTU_TYPES),
        ("Int32", "id", VTU_CELL_IDS),
    ]
    blob, offsets = b"", []
    for _, _, values in arrays:
        offsets.append(len(blob))
        data = values.tobytes()
        head, body = struct.pack("<Q", len(data)), data
        blob += head + body if encoding == "raw" else base64.b64encode(head) + base64.b64encode(body)
    elements = [
        f'<DataArray type="{t}" Name="{n}" NumberOfComponents="{3 if n == "" else 1}" format="appended" offset="{o}"/>'
        for (t, n, _), o in zip(arrays, offsets, strict=True)
    ]
    head = f"""<?xml version="1.0"?>
<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">
<UnstructuredGrid><Piece NumberOfPoints="5" NumberOfCells="3">
<CellData>{elements[4]}</CellData>
<Points>{elements[0]}</Points>
<Cells>{"".join(elements[1:4])}</Cells>
</Piece></UnstructuredGrid>
<AppendedData encoding="{encoding}">
   _"""
    path = tmp_path / "appended.vtu"
    path.write_bytes(head.encode() + blob + b"\n</AppendedData>\n</VTKFile>\n")
    check_vtu_mixed(pio.read_vtu(path))


VTU_ASCII = """\
<?xml version="1.0"?>
<VTKFile type="UnstructuredGrid" version="0.1">
  <UnstructuredGrid>
    <Piece NumberOfPoints="5" NumberOfCells="3">
      <PointData>
        <DataArray type="Float32" Name="temperature" format="ascii">1 2 3 4 5</DataArray>
      </PointData>
      <Points>
        <DataArray type="Float32" NumberOfComponents="3" format="ascii">
          0 0 0  1 0 0
          0 1 0  0 0 1
          1 1 1
        </DataArray>
      </Points>
      <Cells>
        <DataArray type="Int32" Name="connectivity" format="ascii">
          0 1 2
          0 1 2 3
          1 2 3 4
        </DataArray>
        <DataArray type="Int32" Name="offsets" format="ascii">3 7 11</DataArray>
        <DataArray type="UInt8" Name="types" format="ascii">5 10 10</DataArray>
      </Cells>
    </Piece>
  </UnstructuredGrid>
</VTKFile>
"""


def test_read_vtu_ascii_handwritten(tmp_path: Path) -> None:
    mesh = pio.read_vtu(write_text(tmp_path, "ascii.vtu", VTU_ASCII))
    np.testing.assert_array_equal(mesh.points, VTU_POINTS)
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3], [1, 2, 3, 4]])
    assert mesh.point_data["temperature"].dtype == np.float32
    assert mesh.cell_data == {}


MEDIT = """\
# A Medit mesh with the tokens spread out
MeshVersionFormatted
  2
Dimension 3   # comment after a value
Vertices 5
0 0 0 1   1 0 0 1
0 1 0 2
0 0
  1 3
1 1 1 4
Edges 1
1 2 0
Triangles
1
1 2 3 7
Corners 2 1 2
Tetrahedra 2
1 2 3 4 11 2 3 4
5
12
End
"""


def test_read_medit_tokens_across_lines_and_comments(tmp_path: Path) -> None:
    mesh = pio.read_tet_mesh(write_text(tmp_path, "spread.mesh", MEDIT))
    np.testing.assert_array_equal(mesh.points, VTU_POINTS)
    np.testing.assert_array_equal(mesh.tets, [[0, 1, 2, 3], [1, 2, 3, 4]])
    np.testing.assert_array_equal(mesh.point_data["medit:ref"], [1, 1, 2, 3, 4])
    np.testing.assert_array_equal(mesh.cell_data["medit:ref"], [11, 12])


# --------------------------------------------------------------------------
# Malformed Gmsh files: each line number refers to the BASE_MSH line changed

BASE_MSH = """\
$MeshFormat
4.1 0 8
$EndMeshFormat
$Nodes
1 5 1 5
3 1 0 5
1
2
3
4
5
0 0 0
1 0 0
0 1 0
0 0 1
1 1 1
$EndNodes
$Elements
1 2 1 2
3 1 4 2
1 1 2 3 4
2 2 3 4 5
$EndElements
""".splitlines()


def msh_variant(tmp_path: Path, changes: dict[int, str], keep: int | None = None) -> Path:
    """BASE_MSH with 1-based lines replaced, truncated to ``keep`` lines."""
    lines = list(BASE_MSH)
    for number, text in changes.items():
        lines[number - 1] = text
    return write_text(tmp_path, "bad.msh", "\n".join(lines[:keep]) + "\n")


def test_base_msh_is_valid(tmp_path: Path) -> None:
    assert pio.read_msh(msh_variant(tmp_path, {})).tets.shape == (2, 4)


@pytest.mark.parametrize(
    ("changes", "keep", "line", "message"),
    [
        ({}, 21, 21, "unexpected end of file in $Elements"),
        ({}, 22, 22, "unexpected end of file in $Elements"),
        ({}, 9, 9, "unexpected end of file in $Nodes"),
        ({13: "1 0 O"}, None, 13, "invalid number 'O' in node coordinates"),
        ({22: "2 2 3 4 17"}, None, 22, "node tag 17 is not defined"),
        ({22: "2 2 3 4"}, None, 22, "expected 4 node tags for a tetrahedron, got 3"),
        ({21: "1 1 2.5 3 4"}, None, 21, "invalid integer '2.5'"),
        ({14: "0 nan 0"}, None, 14, "non-finite coordinate in node tag 3"),
        ({20: "2 1 2 2", 21: "1 1 2 3", 22: "2 2 3 4"}, None, 18, "no 4-node tetrahedra (element type 4)"),
        ({1: "hello world"}, None, 1, "expected '$MeshFormat'"),
        ({1: "$NOD"}, None, 1, "version 1"),
        ({2: "3.0 0 8"}, None, 2, "MSH version '3.0' is not supported"),
        ({20: "3 1 11 2"}, None, 20, "second-order tetrahedra are not supported"),
        ({5: "1 6 1 5"}, None, 5, "announces 6 nodes, the blocks hold 5"),
        ({8: "1"}, None, 8, "node tag 1 is defined twice"),
        ({19: "1 3 1 3", 20: "3 1 4 3"}, None, 23, "fewer entries than announced"),
        ({19: "1 1 1 1", 20: "3 1 4 1"}, None, 22, "expected '$EndElements'"),
        ({18: "stray text"}, None, 18, "expected a section header"),
        ({18: "$Unknown"}, None, 23, "unexpected end of file in $Unknown"),
        ({6: "3 1 0 5 9"}, None, 6, "expected 4 integers in a node block header, got 5"),
        ({18: "$Nodes"}, None, 18, "duplicate $Nodes section"),
        ({19: "1 3 1 2"}, None, 19, "$Elements header announces 3 elements, the blocks hold 2"),
        ({19: "1 2 1 99999999999999999999"}, None, 19, "does not fit in 64 bits"),
    ],
    ids=[
        "truncated-rows",
        "truncated-end",
        "truncated-nodes",
        "bad-number",
        "undefined-tag",
        "three-nodes",
        "float-tag",
        "nan",
        "no-tets",
        "wrong-magic",
        "version-1",
        "version-3",
        "second-order",
        "node-count",
        "duplicate-tag",
        "too-few",
        "too-many",
        "stray-text",
        "unterminated-section",
        "bad-block-header",
        "duplicate-section",
        "element-count",
        "int64-overflow",
    ],
)
def test_malformed_msh(tmp_path: Path, changes: dict[int, str], keep: int | None, line: int, message: str) -> None:
    expect_error(msh_variant(tmp_path, changes, keep), line, message)


def test_read_msh41_parametric_nodes(tmp_path: Path) -> None:
    # Parametric nodes on a volume carry u v w after x y z; they are dropped.
    changes = {6: "3 1 1 5", **{n: BASE_MSH[n - 1] + " 0.5 0.5 0.5" for n in range(12, 17)}}
    mesh = pio.read_msh(msh_variant(tmp_path, changes))
    np.testing.assert_array_equal(mesh.points[4], [1, 1, 1])


def test_msh_node_data_with_undefined_tag(tmp_path: Path) -> None:
    text = GMSH22_MIXED.replace("100 50", "101 50")
    line = text[: text.index("101 50")].count("\n") + 1
    expect_error(write_text(tmp_path, "data.msh", text), line, "node tag 101 is not defined")


def test_msh_element_data_with_reserved_name(tmp_path: Path) -> None:
    text = GMSH41_MIXED.replace('"pressure"', '"gmsh:physical"')
    line = text[: text.index("$ElementData")].count("\n") + 1
    expect_error(write_text(tmp_path, "data.msh", text), line, "name 'gmsh:physical' is reserved")


def test_empty_msh(tmp_path: Path) -> None:
    expect_error(write_text(tmp_path, "empty.msh", ""), 1, "empty file")


def test_binary_garbage_msh_does_not_crash(tmp_path: Path) -> None:
    path = tmp_path / "garbage.msh"
    path.write_bytes(b"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n\xff\xfe\x00\x81\n")
    expect_error(path, 5, "expected 4 integers in the $Nodes header")


# --------------------------------------------------------------------------
# Malformed VTU files


def vtu_variant(tmp_path: Path, old: str, new: str) -> Path:
    assert old in VTU_ASCII
    return write_text(tmp_path, "bad.vtu", VTU_ASCII.replace(old, new, 1))


@pytest.mark.parametrize(
    ("old", "new", "line", "message"),
    [
        ("</Points>", "</Pointz>", 14, "malformed XML: mismatched tag"),
        ("</VTKFile>\n", "", 26, "malformed XML: no element found"),
        ('<VTKFile type="UnstructuredGrid"', '<VTKFile type="PolyData"', 2, "expected VTKFile type 'UnstructuredGrid'"),
        ("          1 2 3 4\n", "          1 2 9 4\n", 19, "point index 9 out of range 0..4 in cell 2"),
        ("          0 1 0  0 0 1\n", "          0 1 0  0 NaN 1\n", 11, "non-finite coordinate in point 3"),
        ("          0 1 0  0 0 1\n", "          0 1 0  0 0,5 1\n", 11, "invalid number '0,5'"),
        ("5 10 10", "5 5 5", 4, "no tetrahedra (VTK_TETRA = 10) among the 3 cells; cell types found: 5"),
        ("5 10 10", "5 10 10 10", 22, "DataArray 'types': has 4 values, expected 3"),
        ("3 7 11", "3 8 11", 21, "cell 1 is a VTK_TETRA with 5 points, expected 4"),
        ('Name="temperature"', 'type="String" Name="temperature"', 6, "malformed XML: duplicate attribute"),
        ('type="Float32" Name="temperature"', 'type="String" Name="temperature"', 6, "unsupported type 'String'"),
        ('format="ascii">1 2 3 4 5', 'format="raw">1 2 3 4 5', 6, "unknown format 'raw'"),
        ('<Piece NumberOfPoints="5"', '<Piece NumberOfPoints="five"', 4, "integer attribute NumberOfPoints"),
        (
            'Float32" NumberOfComponents="3"',
            'Float32" NumberOfComponents="2"',
            9,
            "NumberOfComponents must be 3, got 2",
        ),
        ('"Int32" Name="connectivity"', '"Float64" Name="connectivity"', 16, "must have an integer type"),
        (
            "</PointData>",
            '<DataArray type="Int8" Name="temperature">1 2 3 4 5</DataArray></PointData>',
            7,
            "duplicate array name 'temperature' in <PointData>",
        ),
        ('Name="temperature" ', "", 6, "<DataArray> in <PointData> has no Name"),
        ('format="ascii">3 7 11', 'format="appended" offset="0">3 7 11', 21, "the file has no <AppendedData>"),
        (
            "    </Piece>\n",
            '    </Piece>\n    <Piece NumberOfPoints="0" NumberOfCells="0"/>\n',
            3,
            "expected exactly one <Piece>, found 2",
        ),
    ],
    ids=[
        "mismatched-tag",
        "truncated",
        "polydata",
        "index-out-of-range",
        "nan",
        "bad-number",
        "no-tets",
        "wrong-count",
        "bad-offsets",
        "duplicate-attribute",
        "string-array",
        "unknown-format",
        "bad-count",
        "points-components",
        "float-connectivity",
        "duplicate-name",
        "no-name",
        "appended-without-data",
        "two-pieces",
    ],
)
def test_malformed_vtu_ascii(tmp_path: Path, old: str, new: str, line: int, message: str) -> None:
    expect_error(vtu_variant(tmp_path, old, new), line, message)


def test_vtu_wrong_magic(tmp_path: Path) -> None:
    svg = write_text(tmp_path, "x.vtu", "<?xml version='1.0'?>\n\n<svg/>\n")
    expect_error(svg, 3, "expected root element <VTKFile>")
    expect_error(write_text(tmp_path, "y.vtu", "solid cube\nendsolid\n"), 1, "malformed XML: syntax error")


def replace_payload(text: str, name: str, payload: str) -> str:
    """Swap the base64 payload of DataArray ``name`` for ``payload``."""
    pattern = rf'(Name="{name}" format="binary">)[^<]*(<)'
    changed, count = re.subn(pattern, lambda m: m.group(1) + payload + m.group(2), text)
    assert count == 1
    return changed


def connectivity_payload(text: str) -> str:
    return re.search(r'Name="connectivity" format="binary">([^<]*)<', text).group(1)


def test_vtu_binary_payload_errors_have_no_line(tmp_path: Path) -> None:
    text = vtu_binary(header="UInt64")
    truncated = replace_payload(text, "connectivity", connectivity_payload(text)[:40])
    expect_error(write_text(tmp_path, "a.vtu", truncated), None, "DataArray 'connectivity'", "truncated")
    garbage = replace_payload(text, "connectivity", "!!" + connectivity_payload(text))
    expect_error(write_text(tmp_path, "b.vtu", garbage), None, "DataArray 'connectivity'", "invalid base64")


def test_vtu_binary_index_out_of_range_has_no_line(tmp_path: Path) -> None:
    connectivity = VTU_CONNECTIVITY.copy()
    connectivity[6] = 9
    data = connectivity.tobytes()
    payload = base64.b64encode(struct.pack("<I", len(data))).decode() + base64.b64encode(data).decode()
    text = replace_payload(vtu_binary(), "connectivity", payload)
    expect_error(write_text(tmp_path, "bad.vtu", text), None, "point index 9 out of range 0..4 in cell 1")


def test_vtu_unclosed_appended_data(tmp_path: Path) -> None:
    text = VTU_ASCII.replace("</VTKFile>", '<AppendedData encoding="raw">_abc')
    expect_error(write_text(tmp_path, "bad.vtu", text), 26, "<AppendedData> is not closed")


def test_vtu_unsupported_compressor(tmp_path: Path) -> None:
    text = vtu_binary(block_size=16).replace("vtkZLibDataCompressor", "vtkLZ4DataCompressor")
    expect_error(write_text(tmp_path, "lz4.vtu", text), 2, "unsupported compressor 'vtkLZ4DataCompressor'")


def test_vtu_corrupt_zlib_block_has_no_line(tmp_path: Path) -> None:
    head = base64.b64encode(struct.pack("<4I", 1, 88, 88, 16)).decode()
    body = base64.b64encode(b"not zlib at all!").decode()
    text = replace_payload(vtu_binary(block_size=16), "connectivity", head + body)
    expect_error(write_text(tmp_path, "bad.vtu", text), None, "decompression of block 0 failed")


# --------------------------------------------------------------------------
# Malformed Medit files; line numbers refer to BASE_MEDIT

BASE_MEDIT = """\
MeshVersionFormatted 1
Dimension 3
Vertices
5
0 0 0 0
1 0 0 0
0 1 0 0
0 0 1 0
1 1 1 0
Tetrahedra
2
1 2 3 4 1
2 3 4 5 1
End
""".splitlines()


def medit_variant(tmp_path: Path, changes: dict[int, str], keep: int | None = None) -> Path:
    lines = list(BASE_MEDIT)
    for number, text in changes.items():
        lines[number - 1] = text
    return write_text(tmp_path, "bad.mesh", "\n".join(lines[:keep]) + "\n")


def test_base_medit_is_valid(tmp_path: Path) -> None:
    assert pio.read_medit(medit_variant(tmp_path, {})).tets.shape == (2, 4)


@pytest.mark.parametrize(
    ("changes", "keep", "line", "message"),
    [
        ({}, 12, 12, "unexpected end of file in Tetrahedra"),
        ({}, 13, 13, "missing 'End' keyword"),
        ({7: "0 1 zero 0"}, None, 7, "invalid number 'zero' in Vertices"),
        ({13: "2 3 4 6 1"}, None, 13, "vertex index 6 out of range 1..5 in tetrahedron 2"),
        ({12: "0 2 3 4 1"}, None, 12, "vertex index 0 out of range 1..5 in tetrahedron 1"),
        ({8: "0 0 inf 0"}, None, 8, "non-finite coordinate in vertex 4"),
        ({11: "0", 12: "", 13: ""}, None, 11, "no tetrahedra"),
        ({10: "Triangles", 11: "2", 12: "1 2 3 1", 13: "2 3 4 1"}, None, 14, "no tetrahedra"),
        ({1: "solid cube"}, None, 1, "expected 'MeshVersionFormatted'"),
        ({1: "MeshVersionFormatted 7"}, None, 1, "unsupported MeshVersionFormatted 7"),
        ({2: "Dimension 2"}, None, 2, "only 3-D meshes are supported"),
        ({10: "Tetrahedrons"}, None, 10, "unknown keyword 'Tetrahedrons'"),
        ({4: "4"}, None, 9, "expected a keyword, got the number '1'"),
        ({11: "-2"}, None, 11, "expected an integer >= 0 after 'Tetrahedra', got '-2'"),
        ({13: "2 3 4 5 1.5"}, None, 13, "invalid integer '1.5' in Tetrahedra"),
        ({10: "TetrahedraP2"}, None, 10, "second-order tetrahedra are not supported"),
        ({2: "Corners 0"}, None, 2, "'Corners' before 'Dimension'"),
        ({10: "Vertices"}, None, 10, "duplicate 'Vertices' section"),
        ({3: "Corners", 4: "20"}, None, 14, "no 'Vertices' section"),
    ],
    ids=[
        "truncated",
        "missing-end",
        "bad-number",
        "index-too-large",
        "index-zero",
        "inf",
        "zero-tets",
        "only-triangles",
        "wrong-magic",
        "bad-version",
        "dimension-2",
        "unknown-keyword",
        "count-too-small",
        "negative-count",
        "float-ref",
        "second-order",
        "before-dimension",
        "duplicate-vertices",
        "no-vertices",
    ],
)
def test_malformed_medit(tmp_path: Path, changes: dict[int, str], keep: int | None, line: int, message: str) -> None:
    expect_error(medit_variant(tmp_path, changes, keep), line, message)


# --------------------------------------------------------------------------
# Dispatch, errors and writer validation


def test_unknown_suffix(tmp_path: Path) -> None:
    path = write_text(tmp_path, "points.xyz", "0 0 0\n")
    expect_error(path, None, "unknown suffix '.xyz' (supported: .msh, .vtu, .mesh; through meshio: .vtk")
    points, tets = cube_mesh()
    with pytest.raises(ValueError, match=r"unknown suffix '\.xyz'"):
        pio.write_tet_mesh(path, points, tets)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_missing_file(tmp_path: Path, suffix: str) -> None:
    with pytest.raises(FileNotFoundError):
        pio.read_tet_mesh(tmp_path / f"missing{suffix}")


def test_mesh_format_error_is_value_error_and_pickles() -> None:
    error = pio.MeshFormatError("a.msh", 3, "node tag 4 is not defined")
    assert isinstance(error, ValueError)
    assert str(error) == "a.msh:3: node tag 4 is not defined"
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.path, copy.line, copy.reason, str(copy)) == ("a.msh", 3, error.reason, str(error))
    assert str(pio.MeshFormatError("b.vtu", None, "bad payload")) == "b.vtu: bad payload"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"points": np.zeros((8, 2))}, r"points must have shape \(n, 3\), got \(8, 2\)"),
        ({"points": np.full((8, 3), np.nan)}, "points must be finite"),
        ({"tets": np.zeros((5, 3), dtype=int)}, r"tets must have shape \(m, 4\), got \(5, 3\)"),
        ({"tets": np.zeros((5, 4))}, "tets must have an integer dtype, got float64"),
        ({"tets": np.zeros((0, 4), dtype=int)}, "at least one tetrahedron"),
        ({"tets": np.full((5, 4), 8)}, r"index outside 0\.\.7"),
        (
            {"point_data": {"u": np.zeros(7)}},
            r"point_data\['u'\] must have shape \(n,\) or \(n, k\) with n = 8, got \(7,\)",
        ),
        ({"cell_data": {"c": np.zeros((5, 2, 2))}}, r"cell_data\['c'\] must have shape \(m,\) or \(m, k\)"),
        ({"cell_data": {"c": np.array(["a"] * 5)}}, r"cell_data\['c'\] must be numeric"),
    ],
    ids=[
        "points-2d",
        "points-nan",
        "tets-3",
        "tets-float",
        "tets-empty",
        "tets-range",
        "point-data-rows",
        "cell-data-3d",
        "cell-data-str",
    ],
)
@pytest.mark.parametrize("suffix", SUFFIXES)
def test_writer_validation(tmp_path: Path, suffix: str, change: dict, message: str) -> None:
    points, tets = cube_mesh()
    arguments = {"points": points, "tets": tets, "point_data": None, "cell_data": None, **change}
    with pytest.raises(ValueError, match=message):
        pio.write_tet_mesh(tmp_path / f"out{suffix}", **arguments)


def test_format_specific_writer_limits(tmp_path: Path) -> None:
    points, tets = cube_mesh()
    with pytest.raises(ValueError, match="1, 3 or 9"):
        pio.write_msh(tmp_path / "a.msh", points, tets, {"uv": points[:, :2]})
    with pytest.raises(ValueError, match="constant within each 'gmsh:entity'"):
        pio.write_msh(
            tmp_path / "a.msh", points, tets, cell_data={"gmsh:entity": np.ones(5, int), "gmsh:physical": np.arange(5)}
        )
    with pytest.raises(ValueError, match=r"'gmsh:physical'\] must be >= 0"):
        pio.write_msh(tmp_path / "a.msh", points, tets, cell_data={"gmsh:physical": -np.ones(5, int)})
    with pytest.raises(ValueError, match=r"'gmsh:entity'\] must be >= 1"):
        pio.write_msh(tmp_path / "a.msh", points, tets, cell_data={"gmsh:entity": np.zeros(5, int)})
    with pytest.raises(ValueError, match="must not contain"):
        pio.write_msh(tmp_path / "a.msh", points, tets, {'say "hi"': points[:, 0]})
    with pytest.raises(ValueError, match="only store integer 'medit:ref'"):
        pio.write_medit(tmp_path / "a.mesh", points, tets, {"u": points})
    with pytest.raises(ValueError, match="cannot store"):
        pio.write_vtu(tmp_path / "a.vtu", points, tets, {"h": np.zeros(8, np.float16)})


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_corrupted_files_only_raise_mesh_format_error(tmp_path: Path, suffix: str) -> None:
    """Truncations and byte flips of a valid file never crash with anything
    but MeshFormatError (no IndexError, KeyError, struct/zlib errors, hangs)."""
    points, tets = cube_mesh()
    good = tmp_path / f"good{suffix}"
    pio.write_tet_mesh(
        good,
        points,
        tets,
        *(
            ({"medit:ref": np.arange(8)}, {"medit:ref": np.arange(5)})
            if suffix == ".mesh"
            else ({"s": points[:, 0]}, {"c": np.arange(5.0)})
        ),
    )
    data = good.read_bytes()
    bad = tmp_path / f"bad{suffix}"
    rng = np.random.default_rng(7)
    variants = [data[:cut] for cut in range(0, len(data), 13)]
    for _ in range(100):
        flipped = bytearray(data)
        for position in rng.integers(0, len(data), size=3):
            flipped[position] = int(rng.choice(list(b"0 9-.\n$<>_=e#x\xff")))
        variants.append(bytes(flipped))
    for variant in variants:
        bad.write_bytes(variant)
        try:
            pio.read_tet_mesh(bad)
        except pio.MeshFormatError as error:
            assert error.line is None or error.line >= 1


# --------------------------------------------------------------------------
# Formats through meshio: the mesh and its data, and meshio's failures named


@pytest.mark.parametrize("suffix", [".vtk", ".xdmf", ".inp"])
def test_meshio_formats_round_trip(tmp_path: Path, suffix: str) -> None:
    points, tets = grid_mesh(2)
    points[0] = [0.0, 0.0, 0.0]  # the lossy formats (Abaqus writes text) keep ordinary floats
    data = {"temperature": np.linspace(0.0, 1.0, len(points))} if suffix != ".inp" else None
    path = tmp_path / f"grid{suffix}"
    pio.write_tet_mesh(path, points, tets, point_data=data)
    mesh = pio.read_tet_mesh(path)
    np.testing.assert_allclose(mesh.points, points, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(mesh.tets, tets)
    if data:
        np.testing.assert_allclose(mesh.point_data["temperature"], data["temperature"])


def test_binary_msh_is_read_through_meshio(tmp_path: Path) -> None:
    import meshio

    points, tets = cube_mesh()
    path = tmp_path / "cube.msh"
    meshio.write(path, meshio.Mesh(points, [("tetra", tets)]), file_format="gmsh", binary=True)
    assert b"\n4.1 1 8" in path.read_bytes()[:40]
    mesh = pio.read_tet_mesh(path)
    assert same_bits(mesh.points, points) and same_bits(mesh.tets, tets)


@pytest.mark.parametrize("name", ["grid.su2", "grid.vol", "grid.vol.gz", "grid.med", "grid.mdpa"])
def test_any_format_meshio_reads_is_read(tmp_path: Path, name: str) -> None:
    import meshio

    points, tets = grid_mesh(2)
    points[0] = [0.0, 0.0, 0.0]
    path = tmp_path / name
    meshio.write(path, meshio.Mesh(points, [("tetra", tets)]))
    mesh = pio.read_tet_mesh(path)
    np.testing.assert_allclose(mesh.points, points, rtol=1e-7, atol=1e-12)
    np.testing.assert_array_equal(mesh.tets, tets)


def test_meshio_failures_are_named_errors_not_exits(tmp_path: Path) -> None:
    import meshio

    expect_error(write_text(tmp_path, "junk.vtk", "not a vtk file\n1 2 3\n"), None, "junk.vtk", "not a readable vtk file")
    # a file that says binary Gmsh but is not
    expect_error(write_text(tmp_path, "fake.msh", "$MeshFormat\n4.1 1 8\ngarbage\n"), None, "not a readable gmsh file")
    surface = tmp_path / "tri.vtk"
    meshio.write(surface, meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))]))
    expect_error(surface, None, "no 4-node tetrahedra", "triangle", "pliant mesh tetrahedralize")
    quadratic = tmp_path / "t10.vtk"
    p10 = np.random.default_rng(0).uniform(size=(10, 3))
    meshio.write(quadratic, meshio.Mesh(p10, [("tetra10", np.arange(10)[None, :])]))
    expect_error(quadratic, None, "higher-order tetrahedra are not supported")
    with pytest.raises(FileNotFoundError, match="missing.inp"):
        pio.read_tet_mesh(tmp_path / "missing.inp")
    with pytest.raises(ValueError, match="unknown suffix '.abc'.*every other format meshio reads"):
        pio.read_tet_mesh(write_text(tmp_path, "part.abc", "0 0 0\n"))
    with pytest.raises(ValueError, match="points must be finite"):  # pliant's checks before meshio's writer
        pio.write_tet_mesh(tmp_path / "bad.vtk", np.full((4, 3), np.nan), np.array([[0, 1, 2, 3]]))
