"""Reading and writing tetrahedral meshes.

Three file formats have pliant's own readers and writers, chosen by file suffix (others, and
binary ``.msh``, go through meshio: see :mod:`pliant.io_meshio`):

* ``.msh``  -- Gmsh, ASCII MSH 4.1 / 4.0 / 2.2 (read), ASCII MSH 4.1 (write);
* ``.vtu``  -- VTK XML UnstructuredGrid, ``ascii``, ``binary`` and
  ``appended`` DataArrays, optionally zlib- or LZMA-compressed (read), ``ascii`` (write);
* ``.mesh`` -- Medit / INRIA mesh, ASCII (read and write).

All functions work with plain numpy arrays:

* ``points``: float64, shape (n, 3), coordinates in metres;
* ``tets``: int64, shape (m, 4), 0-based indices into ``points``;
* ``point_data``: name -> array of shape (n,) or (n, k);
* ``cell_data``: name -> array of shape (m,) or (m, k), one row per tetrahedron.

Only 4-node tetrahedra are kept; other elements (triangles, lines, ...) in a
file are ignored, and cell data is filtered to the tetrahedra.

Format-specific labels travel as data arrays with reserved names:

* Gmsh: ``cell_data["gmsh:physical"]`` (physical group tag, 0 = none) and
  ``cell_data["gmsh:entity"]`` (elementary volume tag), both int64, with the
  names of the 3-D physical groups in ``TetMeshData.physical_names``; other
  arrays are stored as ``$NodeData`` / ``$ElementData`` (1, 3 or 9
  components, read back as float64).
* Medit: ``point_data["medit:ref"]`` and ``cell_data["medit:ref"]`` (int64);
  the format cannot store anything else.
* VTU stores any numeric array with its dtype.

Arrays of shape (n, 1) are written as one component and read back as (n,).

Every malformed or unsupported file raises :class:`MeshFormatError` with the
path and, where the format is line-based, the 1-based line number.
"""

from __future__ import annotations

import base64
import binascii
import functools
import itertools
import lzma
import math
import os
import re
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, NoReturn
from xml.etree import ElementTree as ET
from xml.parsers import expat
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = [
    "MeshFormatError",
    "TetMeshData",
    "read_tet_mesh",
    "write_tet_mesh",
    "read_msh",
    "write_msh",
    "read_vtu",
    "write_vtu",
    "read_medit",
    "write_medit",
]

PathLike = str | os.PathLike[str]
ArrayDict = dict[str, np.ndarray]
# Maps the index of a value (token) in a parsed sequence to its 1-based line.
LineOf = Callable[[int], int | None]


class MeshFormatError(ValueError):
    """A mesh file is malformed or uses an unsupported feature.

    Attributes:
        path: the file that was read.
        line: 1-based line number of the problem, or None when the problem is
            not tied to a line (e.g. inside a binary VTU payload).
        reason: the bare description, without the ``path:line:`` prefix.
    """

    def __init__(self, path: PathLike, line: int | None, reason: str) -> None:
        self.path = os.fspath(path)
        self.line = line
        self.reason = reason
        where = self.path if line is None else f"{self.path}:{line}"
        super().__init__(f"{where}: {reason}")

    def __reduce__(self) -> tuple[type[MeshFormatError], tuple[str, int | None, str]]:
        # The default pickling passes the formatted message as the only
        # argument, which does not match __init__ (matters for multiprocessing).
        return (type(self), (self.path, self.line, self.reason))


@dataclass(frozen=True)
class TetMeshData:
    """A tetrahedral mesh as read from a file.

    Attributes:
        points: float64 (n, 3) vertex coordinates in metres, C-contiguous.
        tets: int64 (m, 4) 0-based vertex indices, C-contiguous.
        point_data: per-vertex arrays, shape (n,) or (n, k).
        cell_data: per-tetrahedron arrays, shape (m,) or (m, k).
        physical_names: Gmsh ``$PhysicalNames`` of volumes, tag -> name
            (empty for other formats).
    """

    points: np.ndarray
    tets: np.ndarray
    point_data: ArrayDict = field(default_factory=dict)
    cell_data: ArrayDict = field(default_factory=dict)
    physical_names: dict[int, str] = field(default_factory=dict)


# --------------------------------------------------------------------------
# Dispatch


def read_tet_mesh(path: PathLike) -> TetMeshData:
    """Read a tetrahedral mesh, choosing the format from the suffix.

    Supported suffixes: ``.msh`` (Gmsh), ``.vtu`` (VTK XML), ``.mesh`` (Medit).

    Raises:
        MeshFormatError: unknown suffix, or malformed/unsupported content.
        FileNotFoundError: the file does not exist.
    """
    return _reader_for(path)(path)


def write_tet_mesh(
    path: PathLike,
    points: np.ndarray,
    tets: np.ndarray,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    physical_names: Mapping[int, str] | None = None,
) -> None:
    """Write a tetrahedral mesh, choosing the format from the suffix.

    Args:
        path: target file; ``.msh``, ``.vtu`` or ``.mesh``.
        points: (n, 3) vertex coordinates in metres.
        tets: (m, 4) integer 0-based vertex indices.
        point_data: optional name -> (n,) or (n, k) arrays.
        cell_data: optional name -> (m,) or (m, k) arrays.
        physical_names: optional names of ``gmsh:physical`` tags; only
            ``.msh`` stores them (other formats keep the tags alone).

    Raises:
        ValueError: unknown suffix, bad shapes, or data the format cannot store.
    """
    from .io_meshio import MESHIO_FORMATS, MeshioFailure, write_with_meshio

    writers = {".msh": write_msh, ".vtu": write_vtu, ".mesh": write_medit}
    suffix = Path(path).suffix.lower()
    if suffix in MESHIO_FORMATS:
        checked = _prepare_write(points, tets, point_data, cell_data)  # pliant's checks first
        try:
            write_with_meshio(path, *checked)
        except MeshioFailure as e:
            raise ValueError(f"{os.fspath(path)}: {e}") from None
        return
    if suffix not in writers:
        raise ValueError(f"{os.fspath(path)}: {_unknown_suffix(suffix)}")
    if suffix == ".msh":
        write_msh(path, points, tets, point_data, cell_data, physical_names=physical_names)
        return
    writers[suffix](path, points, tets, point_data, cell_data)


def _reader_for(path: PathLike) -> Callable[[PathLike], TetMeshData]:
    from .io_meshio import read_format

    readers = {".msh": read_msh, ".vtu": read_vtu, ".mesh": read_medit}
    suffix = Path(path).suffix.lower()
    if suffix == ".msh" and _is_binary_msh(path):
        return functools.partial(_read_through_meshio, file_format="gmsh")
    if suffix in readers:
        return readers[suffix]
    file_format = read_format(path)
    if file_format is None:
        raise MeshFormatError(path, None, _unknown_suffix(suffix))
    return functools.partial(_read_through_meshio, file_format=file_format)


def _read_through_meshio(path: PathLike, file_format: str) -> TetMeshData:
    from .io_meshio import MeshioFailure, read_with_meshio

    try:
        return _mesh(*read_with_meshio(path, file_format))
    except MeshioFailure as e:
        raise MeshFormatError(path, None, str(e)) from None


def _is_binary_msh(path: PathLike) -> bool:
    """A Gmsh file whose $MeshFormat says file-type 1 (binary): read through meshio."""
    try:
        with open(path, "rb") as f:
            head = f.read(64).split(b"\n")
    except OSError:
        return False  # the reader reports it
    return len(head) > 1 and head[0].strip() == b"$MeshFormat" and head[1].split()[1:2] == [b"1"]


def _unknown_suffix(suffix: str) -> str:
    return (f"unknown suffix {suffix!r} (supported: .msh, .vtu, .mesh; through meshio: .vtk, .xdmf, "
            ".xmf, .inp and every other format meshio reads)")


# --------------------------------------------------------------------------
# Helpers shared by the readers


def _read_text(path: PathLike) -> str:
    """Whole file as text; undecodable bytes become U+FFFD.

    Decoding leniently lets the parsers report binary content as a concrete
    format problem (e.g. "binary .msh files are not supported") at its line,
    instead of failing on the first stray byte.
    """
    with open(path, "rb") as f:
        raw = f.read()
    return raw.decode("utf-8", errors="replace").removeprefix("\ufeff")


_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _excerpt(text: str) -> str:
    """Quote file content for a message, shortened so binary junk or long
    lines do not flood it."""
    return repr(text if len(text) <= 40 else text[:40] + "...")


def _to_array(path: PathLike, tokens: list[str], dtype: type, what: str, line_of: LineOf) -> np.ndarray:
    """Convert string tokens to a 1-D array, naming the first bad token."""
    try:
        return np.array(tokens, dtype=dtype)
    except (ValueError, OverflowError):
        pass
    # Slow path, only taken for broken files: find the offending token.
    bad = next(i for i, token in enumerate(tokens) if not _parses(token, dtype))
    kind = "number" if np.dtype(dtype).kind == "f" else "integer"
    raise MeshFormatError(path, line_of(bad), f"invalid {kind} {_excerpt(tokens[bad])} in {what}")


def _parses(token: str, dtype: type) -> bool:
    try:
        np.array([token], dtype=dtype)
    except (ValueError, OverflowError):
        return False
    return True


def _check_finite(path: PathLike, points: np.ndarray, line_of: LineOf, label: Callable[[int], str]) -> None:
    """Reject NaN/inf coordinates; ``label(i)`` names point i in the message."""
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise MeshFormatError(path, line_of(i), f"non-finite coordinate in {label(i)}: {points[i].tolist()}")


def _mesh(points: np.ndarray, tets: np.ndarray, point_data: ArrayDict, cell_data: ArrayDict) -> TetMeshData:
    return TetMeshData(
        points=np.ascontiguousarray(points, dtype=np.float64),
        tets=np.ascontiguousarray(tets, dtype=np.int64),
        point_data={k: np.ascontiguousarray(v) for k, v in point_data.items()},
        cell_data={k: np.ascontiguousarray(v) for k, v in cell_data.items()},
    )


# --------------------------------------------------------------------------
# Helpers shared by the writers


def _prepare_write(
    points: np.ndarray,
    tets: np.ndarray,
    point_data: Mapping[str, np.ndarray] | None,
    cell_data: Mapping[str, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray, ArrayDict, ArrayDict]:
    """Validate writer arguments and normalise dtypes.

    Returns float64 (n, 3) points, int64 (m, 4) tets, and data dicts whose
    arrays have n (resp. m) rows and a numeric dtype (bool becomes uint8).
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
    if pts.dtype.kind not in "iuf":
        raise ValueError(f"points must be real numbers, got dtype {pts.dtype}")
    pts = pts.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise ValueError(f"points must be finite, row {int(bad[0])} is {pts[bad[0]].tolist()}")

    cells = np.asarray(tets)
    if cells.ndim != 2 or cells.shape[1] != 4:
        raise ValueError(f"tets must have shape (m, 4), got {cells.shape}")
    if cells.dtype.kind not in "iu":
        raise ValueError(f"tets must have an integer dtype, got {cells.dtype}")
    if cells.shape[0] == 0:
        raise ValueError("tets must contain at least one tetrahedron, got shape (0, 4)")
    cells = cells.astype(np.int64)
    out_of_range = (cells < 0) | (cells >= pts.shape[0])
    if out_of_range.any():
        row = int(np.flatnonzero(out_of_range.any(axis=1))[0])
        raise ValueError(f"tets row {row} = {cells[row].tolist()} has an index outside 0..{pts.shape[0] - 1}")
    return (
        pts,
        cells,
        _prepare_data("point_data", point_data, pts.shape[0], "n"),
        _prepare_data("cell_data", cell_data, cells.shape[0], "m"),
    )


def _prepare_data(argument: str, data: Mapping[str, np.ndarray] | None, rows: int, symbol: str) -> ArrayDict:
    result: ArrayDict = {}
    for name, values in (data or {}).items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{argument} names must be non-empty strings, got {name!r}")
        array = np.asarray(values)
        if array.ndim not in (1, 2) or array.shape[0] != rows or (array.ndim == 2 and array.shape[1] == 0):
            raise ValueError(
                f"{argument}[{name!r}] must have shape ({symbol},) or ({symbol}, k) "
                f"with {symbol} = {rows}, got {array.shape}"
            )
        if array.dtype.kind == "b":
            array = array.astype(np.uint8)
        if array.dtype.kind not in "iuf":
            raise ValueError(f"{argument}[{name!r}] must be numeric, got dtype {array.dtype}")
        result[name] = array
    return result


def _format_rows(*columns: np.ndarray) -> list[str]:
    """Format arrays with equal row counts as text lines, one row per line.

    Floats use ``repr``, the shortest string that parses back to the same
    double, so written coordinates round-trip bit-exactly.
    """
    rows = len(columns[0])
    pieces = []
    for column in columns:
        table = column.reshape(rows, -1)
        width = table.shape[1]
        fmt = repr if table.dtype.kind == "f" else str
        tokens = list(map(fmt, table.ravel().tolist()))
        pieces.append([" ".join(tokens[r * width : (r + 1) * width]) for r in range(rows)])
    return [" ".join(parts) for parts in zip(*pieces, strict=True)]


def _write_lines(path: PathLike, lines: list[str]) -> None:
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(lines))
        f.write("\n")


# --------------------------------------------------------------------------
# Gmsh .msh

_GMSH_TET = 4
_GMSH_HIGHER_ORDER_TETS = {11: "second", 29: "third", 30: "fourth"}


class _MshLines:
    """Cursor over the non-blank lines of a .msh file, with 1-based numbers."""

    def __init__(self, path: PathLike, text: str) -> None:
        self.path = path
        self.lines = text.split("\n")
        self.pos = 0
        # Line number used for "unexpected end of file": the last line.
        self.last_line = max(1, len(self.lines) - (self.lines[-1] == ""))

    def error(self, line: int | None, reason: str) -> NoReturn:
        raise MeshFormatError(self.path, line, reason)

    def next_or_none(self) -> tuple[int, str] | None:
        while self.pos < len(self.lines):
            text = self.lines[self.pos].strip()
            self.pos += 1
            if text:
                return self.pos, text
        return None

    def next(self, section: str) -> tuple[int, str]:
        """Next data line inside ``$section``; a ``$`` line here means the
        section is shorter than its counts announce."""
        item = self.next_or_none()
        if item is None:
            self.error(self.last_line, f"unexpected end of file in ${section}")
        if item[1].startswith("$"):
            self.error(item[0], f"unexpected {_excerpt(item[1])} in ${section}: fewer entries than announced")
        return item

    def rows(self, count: int, section: str) -> tuple[list[list[str]], list[int]]:
        """The next ``count`` data lines split into tokens, with line numbers."""
        rows, numbers = [], []
        for _ in range(count):
            number, text = self.next(section)
            rows.append(text.split())
            numbers.append(number)
        return rows, numbers

    def ints(self, section: str, count: int, what: str) -> tuple[int, list[int]]:
        """Next line, which must hold exactly ``count`` integers."""
        number, text = self.next(section)
        parts = text.split()
        if len(parts) != count:
            self.error(number, f"expected {count} integers in {what}, got {len(parts)}: {_excerpt(text)}")
        return number, [self.to_int(number, p, what) for p in parts]

    def to_int(self, line: int, token: str, what: str) -> int:
        try:
            value = int(token)
        except ValueError:
            self.error(line, f"invalid integer {_excerpt(token)} in {what}")
        if not _INT64_MIN <= value <= _INT64_MAX:
            self.error(line, f"integer {_excerpt(token)} in {what} does not fit in 64 bits")
        return value

    def check_widths(self, rows: list[list[str]], numbers: list[int], width: int, what: str) -> None:
        for row, number in zip(rows, numbers, strict=True):
            if len(row) != width:
                self.error(number, f"expected {width} values in {what}, got {len(row)}")

    def expect_end(self, section: str) -> None:
        item = self.next_or_none()
        if item is None:
            self.error(self.last_line, f"unexpected end of file in ${section}")
        if item[1] != f"$End{section}":
            self.error(item[0], f"expected '$End{section}', got {_excerpt(item[1])} (more entries than announced?)")

    def skip_section(self, section: str) -> None:
        while (item := self.next_or_none()) is not None:
            if item[1] == f"$End{section}":
                return
        self.error(self.last_line, f"unexpected end of file in ${section}")


def _row_line(numbers: list[int], width: int) -> LineOf:
    """Line of value i in rows of ``width`` values on lines ``numbers``."""
    return lambda i: numbers[i // width]


@dataclass
class _MshData:
    """Raw $NodeData/$ElementData block before tags are resolved."""

    section: str
    name: str
    tags: np.ndarray  # (k,) int64
    values: np.ndarray  # (k, ncomp) float64
    lines: list[int]


@dataclass
class _MshState:
    version: str  # "4.1", "4.0" or "2.2"
    node_tags: list[np.ndarray] = field(default_factory=list)
    node_lines: list[int] = field(default_factory=list)
    coords: list[np.ndarray] = field(default_factory=list)
    coord_lines: list[int] = field(default_factory=list)
    elements_line: int | None = None
    other_types: set[int] = field(default_factory=set)
    tet_tags: list[np.ndarray] = field(default_factory=list)
    tet_nodes: list[np.ndarray] = field(default_factory=list)
    tet_lines: list[int] = field(default_factory=list)
    tet_entity: list[np.ndarray] = field(default_factory=list)
    tet_physical: list[np.ndarray] = field(default_factory=list)
    volume_physical: dict[int, int] = field(default_factory=dict)
    data: list[_MshData] = field(default_factory=list)
    seen: set[str] = field(default_factory=set)
    physical_names: dict[int, str] = field(default_factory=dict)


def read_msh(path: PathLike) -> TetMeshData:
    """Read an ASCII Gmsh file (MSH 4.1, 4.0 or 2.2).

    Node tags may be arbitrary (non-contiguous); vertices are numbered in
    order of appearance. Only 4-node tetrahedra (type 4) are kept. Cell data
    always contains int64 ``gmsh:physical`` and ``gmsh:entity``; ``$NodeData``
    and ``$ElementData`` blocks become float64 arrays (NaN where a block has
    no value; for repeated names the last block wins).

    Returns:
        TetMeshData with points (n, 3) in file units (metres expected).

    Raises:
        MeshFormatError: malformed file, binary or unsupported version,
            second-order tetrahedra, or no tetrahedra.
    """
    cursor = _MshLines(path, _read_text(path))
    state = _MshState(version=_read_msh_header(cursor))
    handlers: dict[str, Callable[[_MshLines, _MshState, int], None]] = {
        "Nodes": _read_msh_nodes,
        "Elements": _read_msh_elements,
        "NodeData": functools.partial(_read_msh_data, section="NodeData"),
        "ElementData": functools.partial(_read_msh_data, section="ElementData"),
        "PhysicalNames": _read_msh_physical_names,
    }
    if state.version != "2.2":
        handlers["Entities"] = _read_msh_entities
    while (item := cursor.next_or_none()) is not None:
        number, text = item
        if not text.startswith("$") or text.startswith("$End"):
            cursor.error(number, f"expected a section header such as '$Nodes', got {_excerpt(text)}")
        name = text[1:].strip()
        handler = handlers.get(name)
        if handler is None:
            # Unknown or irrelevant sections ($Periodic, ...).
            cursor.skip_section(name)
            continue
        if name in ("Nodes", "Elements", "Entities", "PhysicalNames") and name in state.seen:
            cursor.error(number, f"duplicate ${name} section")
        state.seen.add(name)
        handler(cursor, state, number)
        cursor.expect_end(name)
    return _finish_msh(cursor, state)


def _read_msh_header(cursor: _MshLines) -> str:
    item = cursor.next_or_none()
    if item is None:
        cursor.error(cursor.last_line, "empty file, expected '$MeshFormat'")
    number, text = item
    if text.startswith("$NOD"):
        cursor.error(number, "Gmsh MSH version 1 files ($NOD) are not supported; re-export as MSH 4.1 or 2.2")
    if text != "$MeshFormat":
        cursor.error(number, f"expected '$MeshFormat' (is this a Gmsh file?), got {_excerpt(text)}")
    number, text = cursor.next("MeshFormat")
    parts = text.split()
    if len(parts) != 3:
        cursor.error(number, f"expected 'version file-type data-size' in $MeshFormat, got {_excerpt(text)}")
    versions = {"4.1": "4.1", "4": "4.0", "4.0": "4.0", "2.2": "2.2", "2": "2.2", "2.0": "2.2", "2.1": "2.2"}
    if parts[0] not in versions:
        cursor.error(number, f"MSH version {_excerpt(parts[0])} is not supported (supported: 4.1, 4.0, 2.2)")
    if parts[1] != "0":
        reason = f"binary .msh files are not supported (file-type {_excerpt(parts[1])}); save the mesh as ASCII"
        cursor.error(number, reason)
    cursor.to_int(number, parts[2], "$MeshFormat data-size")
    cursor.expect_end("MeshFormat")
    return versions[parts[0]]


def _read_msh_nodes(cursor: _MshLines, state: _MshState, header_line: int) -> None:
    if state.version == "2.2":
        number, (total,) = cursor.ints("Nodes", 1, "the $Nodes header")
        _read_msh_node_block(cursor, state, total, 0, False)
    else:
        width = 4 if state.version == "4.1" else 2
        number, header = cursor.ints("Nodes", width, "the $Nodes header")
        nblocks, total = header[0], header[1]
        for _ in range(nblocks):
            _, (a, b, parametric, count) = cursor.ints("Nodes", 4, "a node block header")
            dim = a if state.version == "4.1" else b
            _read_msh_node_block(cursor, state, count, dim, parametric != 0)
    found = sum(len(t) for t in state.node_tags)
    if found != total:
        cursor.error(number, f"$Nodes header announces {total} nodes, the blocks hold {found}")


def _read_msh_node_block(cursor: _MshLines, state: _MshState, count: int, dim: int, parametric: bool) -> None:
    """One block of nodes: MSH 4.1 lists the tags, then the coordinates;
    4.0 and 2.2 put ``tag x y z`` on one line. Parametric coordinates
    (one per entity dimension) are accepted and dropped."""
    extra = min(dim, 3) if parametric else 0
    path = cursor.path
    if state.version == "4.1":
        rows, tag_lines = cursor.rows(count, "Nodes")
        cursor.check_widths(rows, tag_lines, 1, "a node tag line")
        tags = [r[0] for r in rows]
        rows, coord_lines = cursor.rows(count, "Nodes")
        cursor.check_widths(rows, coord_lines, 3 + extra, "a node coordinate line")
        coords = [t for r in rows for t in r[:3]]
    else:
        rows, tag_lines = cursor.rows(count, "Nodes")
        cursor.check_widths(rows, tag_lines, 4 + extra, "a node line (tag x y z)")
        tags = [r[0] for r in rows]
        coord_lines = tag_lines
        coords = [t for r in rows for t in r[1:4]]
    state.node_tags.append(_to_array(path, tags, np.int64, "node tags", _row_line(tag_lines, 1)))
    values = _to_array(path, coords, np.float64, "node coordinates", _row_line(coord_lines, 3))
    state.coords.append(values.reshape(-1, 3))
    state.node_lines.extend(tag_lines)
    state.coord_lines.extend(coord_lines)


def _read_msh_elements(cursor: _MshLines, state: _MshState, header_line: int) -> None:
    state.elements_line = header_line
    if state.version == "2.2":
        number, (total,) = cursor.ints("Elements", 1, "the $Elements header")
        _read_msh2_elements(cursor, state, total)
        return
    width = 4 if state.version == "4.1" else 2
    number, header = cursor.ints("Elements", width, "the $Elements header")
    nblocks, total = header[0], header[1]
    found = 0
    for _ in range(nblocks):
        block_line, (a, b, etype, count) = cursor.ints("Elements", 4, "an element block header")
        entity = b if state.version == "4.1" else a
        found += count
        _reject_higher_order(cursor, block_line, etype)
        rows, numbers = cursor.rows(count, "Elements")
        if etype != _GMSH_TET:
            state.other_types.add(etype)
            continue
        for row, line in zip(rows, numbers, strict=True):
            if len(row) != 5:
                cursor.error(line, f"expected 4 node tags for a tetrahedron, got {len(row) - 1}")
        table = _to_array(
            cursor.path,
            list(itertools.chain.from_iterable(rows)),
            np.int64,
            "tetrahedron tags",
            _row_line(numbers, 5),
        ).reshape(-1, 5)
        state.tet_tags.append(table[:, 0])
        state.tet_nodes.append(table[:, 1:])
        state.tet_lines.extend(numbers)
        state.tet_entity.append(np.full(count, entity, dtype=np.int64))
    if found != total:
        cursor.error(number, f"$Elements header announces {total} elements, the blocks hold {found}")


def _reject_higher_order(cursor: _MshLines, line: int, etype: int) -> None:
    if etype in _GMSH_HIGHER_ORDER_TETS:
        order = _GMSH_HIGHER_ORDER_TETS[etype]
        cursor.error(line, f"{order}-order tetrahedra are not supported (element type {etype})")


def _read_msh2_elements(cursor: _MshLines, state: _MshState, total: int) -> None:
    """MSH 2.2 element lines: ``tag type ntags tag... node...``."""
    tags, nodes, physical, entity = [], [], [], []
    for _ in range(total):
        line, text = cursor.next("Elements")
        parts = text.split()
        if len(parts) < 3:
            cursor.error(line, f"expected 'tag type number-of-tags ...' in an element line, got {_excerpt(text)}")
        etype = cursor.to_int(line, parts[1], "the element type")
        ntags = cursor.to_int(line, parts[2], "the number of element tags")
        _reject_higher_order(cursor, line, etype)
        if etype != _GMSH_TET:
            state.other_types.add(etype)
            continue
        if ntags < 0:
            cursor.error(line, f"the number of element tags must be >= 0, got {ntags}")
        if len(parts) - 3 - ntags != 4:
            cursor.error(line, f"a tetrahedron line has 3 + {ntags} tags + 4 nodes = {7 + ntags} numbers, "
                               f"got {len(parts)}")
        values = [cursor.to_int(line, p, "an element line") for p in parts]
        tags.append(values[0])
        physical.append(values[3] if ntags >= 1 else 0)
        entity.append(values[4] if ntags >= 2 else 0)
        nodes.append(values[3 + ntags :])
        state.tet_lines.append(line)
    if tags:
        state.tet_tags.append(np.array(tags, dtype=np.int64))
        state.tet_nodes.append(np.array(nodes, dtype=np.int64))
        state.tet_physical.append(np.array(physical, dtype=np.int64))
        state.tet_entity.append(np.array(entity, dtype=np.int64))


def _read_msh_entities(cursor: _MshLines, state: _MshState, header_line: int) -> None:
    """Record each volume's first physical tag; points/curves/surfaces are
    skipped (one entity per line, as Gmsh writes them)."""
    _, (npoints, ncurves, nsurfaces, nvolumes) = cursor.ints("Entities", 4, "the $Entities header")
    for _ in range(npoints + ncurves + nsurfaces):
        cursor.next("Entities")
    for _ in range(nvolumes):
        line, text = cursor.next("Entities")
        parts = text.split()
        # tag, 6 bounding-box values, numPhysicalTags, tags..., numBoundingSurfaces, tags...
        nphysical = cursor.to_int(line, parts[7], "a volume entity") if len(parts) > 8 else -1
        if nphysical < 0 or len(parts) < 9 + nphysical:
            cursor.error(line, f"malformed volume entity line: {_excerpt(text)}")
        tag = cursor.to_int(line, parts[0], "a volume entity")
        state.volume_physical[tag] = cursor.to_int(line, parts[8], "a volume entity") if nphysical else 0


def _read_msh_physical_names(cursor: _MshLines, state: _MshState, header_line: int) -> None:
    """Record the names of 3-D physical groups (lines ``dim tag "name"``)."""
    number, count = cursor.ints("PhysicalNames", 1, "the number of physical names")
    for _ in range(count[0]):
        line, text = cursor.next("PhysicalNames")
        match = re.fullmatch(r'\s*(-?\d+)\s+(-?\d+)\s+"([^"]*)"\s*', text)
        if match is None:
            cursor.error(line, f'expected: dimension tag "name", got {_excerpt(text)}')
        dim, tag, name = int(match.group(1)), int(match.group(2)), match.group(3)
        if dim == 3:
            state.physical_names[tag] = name


def _read_msh_data(cursor: _MshLines, state: _MshState, header_line: int, section: str) -> None:
    """$NodeData / $ElementData: string, real and integer tags, then
    ``tag value...`` lines (integer tags: time step, components, count)."""
    _, (nstrings,) = cursor.ints(section, 1, "the number of string tags")
    strings = [cursor.next(section)[1] for _ in range(nstrings)]
    _, (nreals,) = cursor.ints(section, 1, "the number of real tags")
    for _ in range(nreals):
        cursor.next(section)
    number, (nints,) = cursor.ints(section, 1, "the number of integer tags")
    if nints < 3:
        cursor.error(number, f"expected at least 3 integer tags (time step, components, count), got {nints}")
    integer_tags = [cursor.ints(section, 1, "an integer tag") for _ in range(nints)]
    (ncomp_line, (ncomp,)), (count_line, (count,)) = integer_tags[1], integer_tags[2]
    if not 1 <= ncomp <= 9:
        cursor.error(ncomp_line, f"number of components must be between 1 and 9, got {ncomp}")
    if count < 0:
        cursor.error(count_line, f"number of entries must not be negative, got {count}")
    rows, numbers = cursor.rows(count, section)
    cursor.check_widths(rows, numbers, 1 + ncomp, f"a ${section} line")
    tags = _to_array(cursor.path, [r[0] for r in rows], np.int64, f"${section} tags", _row_line(numbers, 1))
    values = _to_array(
        cursor.path,
        [t for r in rows for t in r[1:]],
        np.float64,
        f"${section} values",
        _row_line(numbers, ncomp),
    ).reshape(count, ncomp)
    name = strings[0].strip('"') if strings else f"{section}{len(state.data)}"
    if name in ("gmsh:physical", "gmsh:entity"):
        cursor.error(header_line, f"${section} name {name!r} is reserved")
    state.data.append(_MshData(section, name, tags, values, numbers))


def _finish_msh(cursor: _MshLines, state: _MshState) -> TetMeshData:
    path = cursor.path
    if "Nodes" not in state.seen:
        cursor.error(cursor.last_line, "no $Nodes section")
    if "Elements" not in state.seen:
        cursor.error(cursor.last_line, "no $Elements section")
    if not state.tet_tags or sum(len(t) for t in state.tet_tags) == 0:
        found = ", ".join(map(str, sorted(state.other_types))) or "none"
        cursor.error(
            state.elements_line, f"no 4-node tetrahedra (element type 4) in $Elements; element types found: {found}"
        )

    node_tags = np.concatenate(state.node_tags)
    points = np.concatenate(state.coords)
    _check_finite(path, points, lambda i: state.coord_lines[i], lambda i: f"node tag {node_tags[i]}")
    order = np.argsort(node_tags, kind="stable")
    sorted_tags = node_tags[order]
    duplicate = np.flatnonzero(sorted_tags[1:] == sorted_tags[:-1])
    if duplicate.size:
        i = int(order[duplicate[0] + 1])
        cursor.error(state.node_lines[i], f"node tag {node_tags[i]} is defined twice")

    tet_nodes = np.concatenate(state.tet_nodes)
    tets = _lookup_tags(sorted_tags, order, tet_nodes)
    missing = np.flatnonzero((tets < 0).any(axis=1))
    if missing.size:
        row = int(missing[0])
        tag = tet_nodes[row][tets[row] < 0][0]
        cursor.error(state.tet_lines[row], f"node tag {tag} is not defined")

    entity = np.concatenate(state.tet_entity)
    if state.tet_physical:
        physical = np.concatenate(state.tet_physical)
    else:
        volumes, inverse = np.unique(entity, return_inverse=True)
        physical = np.array([state.volume_physical.get(int(v), 0) for v in volumes], dtype=np.int64)[inverse]
    cell_data: ArrayDict = {"gmsh:physical": physical, "gmsh:entity": entity}
    point_data: ArrayDict = {}

    tet_tags = np.concatenate(state.tet_tags)
    tet_order = np.argsort(tet_tags, kind="stable")
    duplicate = np.flatnonzero(tet_tags[tet_order][1:] == tet_tags[tet_order][:-1])
    if duplicate.size:
        row = int(tet_order[duplicate[0] + 1])
        cursor.error(state.tet_lines[row], f"element tag {tet_tags[row]} is used twice")
    for block in state.data:
        if block.section == "NodeData":
            index = _lookup_tags(sorted_tags, order, block.tags)
            if (index < 0).any():
                i = int(np.flatnonzero(index < 0)[0])
                cursor.error(block.lines[i], f"node tag {block.tags[i]} is not defined")
            target, rows = point_data, len(points)
        else:
            # Entries for non-tetrahedral elements are dropped.
            index = _lookup_tags(tet_tags[tet_order], tet_order, block.tags)
            target, rows = cell_data, len(tets)
        values = np.full((rows, block.values.shape[1]), np.nan)
        keep = index >= 0
        values[index[keep]] = block.values[keep]
        target[block.name] = values[:, 0] if values.shape[1] == 1 else values
    mesh = _mesh(points, tets, point_data, cell_data)
    mesh.physical_names.update(state.physical_names)
    return mesh


def _lookup_tags(sorted_tags: np.ndarray, order: np.ndarray, tags: np.ndarray) -> np.ndarray:
    """0-based positions of ``tags`` (any shape), -1 where undefined."""
    if sorted_tags.size == 0:
        return np.full(tags.shape, -1, dtype=np.int64)
    position = np.searchsorted(sorted_tags, tags)
    clipped = np.minimum(position, len(sorted_tags) - 1)
    found = sorted_tags[clipped] == tags
    return np.where(found, order[clipped], -1)


def write_msh(
    path: PathLike,
    points: np.ndarray,
    tets: np.ndarray,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
    physical_names: Mapping[int, str] | None = None,
) -> None:
    """Write an ASCII Gmsh MSH 4.1 file.

    Nodes get tags 1..n in one block on the first volume; tetrahedra get tags
    1..m in file order. Without labels all tets form one block on volume 1.
    Integer ``cell_data["gmsh:entity"]`` (positive volume tags) and/or
    ``cell_data["gmsh:physical"]`` (physical tags, 0 = none, constant per
    volume) split them into volumes with physical groups, listed in
    ``$Entities``; one element block per run of equal volume keeps the order.
    Other arrays become ``$NodeData``/``$ElementData`` and must have 1, 3 or
    9 components (a Gmsh restriction).

    Args:
        points: (n, 3) coordinates in metres.
        tets: (m, 4) 0-based vertex indices.
        point_data: optional name -> (n,) or (n, k) arrays.
        cell_data: optional name -> (m,) or (m, k) arrays.
        physical_names: optional tag -> name of physical volumes, written
            as ``$PhysicalNames``.

    Raises:
        ValueError: bad shapes, labels, names or component counts.
    """
    pts, cells, nodal, elemental = _prepare_write(points, tets, point_data, cell_data)
    for tag, name in (physical_names or {}).items():
        if not isinstance(tag, (int, np.integer)) or tag < 1 or not isinstance(name, str) or '"' in name or "\n" in name:
            raise ValueError(f"physical name {tag!r}: {name!r} must be a positive tag and a name without '\"' or newlines")
    entity = elemental.pop("gmsh:entity", None)
    physical = elemental.pop("gmsh:physical", None)
    for name, labels in (("gmsh:entity", entity), ("gmsh:physical", physical)):
        if labels is not None and (labels.ndim != 1 or labels.dtype.kind not in "iu"):
            raise ValueError(f"cell_data[{name!r}] must be a 1-D integer array, got {labels.dtype} {labels.shape}")
    m = len(cells)
    if physical is None:
        physical = np.zeros(m, dtype=np.int64)
    if (physical < 0).any():
        raise ValueError("cell_data['gmsh:physical'] must be >= 0 (0 = no physical group)")
    if entity is None:
        # One volume per physical group, numbered 1, 2, ... in sorted order.
        entity = np.unique(physical, return_inverse=True)[1].reshape(-1) + 1
    if (entity < 1).any():
        raise ValueError("cell_data['gmsh:entity'] must be >= 1 (Gmsh entity tags are positive)")
    volumes, first, inverse = np.unique(entity, return_index=True, return_inverse=True)
    volume_physical = physical[first]
    if (volume_physical[inverse.reshape(-1)] != physical).any():
        raise ValueError("cell_data['gmsh:physical'] must be constant within each 'gmsh:entity' volume")
    for kind, data in (("point_data", nodal), ("cell_data", elemental)):
        for name, values in data.items():
            width = 1 if values.ndim == 1 else values.shape[1]
            if width not in (1, 3, 9):
                raise ValueError(f"{kind}[{name!r}] has {width} components; Gmsh stores 1, 3 or 9")
            if '"' in name or "\n" in name:
                raise ValueError(f"{kind} name {name!r} must not contain '\"' or newlines")

    n = len(pts)
    lines = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat"]
    if physical_names:
        lines += ["$PhysicalNames", str(len(physical_names))]
        lines += [f'3 {int(tag)} "{name}"' for tag, name in sorted(physical_names.items())]
        lines.append("$EndPhysicalNames")
    lines += ["$Entities", f"0 0 0 {len(volumes)}"]
    for j, tag in enumerate(volumes):
        corners = pts[cells[inverse.reshape(-1) == j].ravel()]
        box = _format_rows(np.concatenate([corners.min(axis=0), corners.max(axis=0)])[None, :])[0]
        groups = f"1 {volume_physical[j]}" if volume_physical[j] else "0"
        lines.append(f"{tag} {box} {groups} 0")
    lines += ["$EndEntities", "$Nodes", f"1 {n} 1 {n}", f"3 {volumes[0]} 0 {n}"]
    node_tags = np.arange(1, n + 1, dtype=np.int64)
    lines += _format_rows(node_tags)
    lines += _format_rows(pts)
    lines += ["$EndNodes", "$Elements"]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(entity)) + 1])
    ends = np.concatenate([starts[1:], [m]])
    lines.append(f"{len(starts)} {m} 1 {m}")
    element_tags = np.arange(1, m + 1, dtype=np.int64)
    for start, end in zip(starts, ends, strict=True):
        lines.append(f"3 {entity[start]} {_GMSH_TET} {end - start}")
        lines += _format_rows(element_tags[start:end], cells[start:end] + 1)
    lines.append("$EndElements")
    for section, data, tags in (("NodeData", nodal, node_tags), ("ElementData", elemental, element_tags)):
        for name, values in data.items():
            width = 1 if values.ndim == 1 else values.shape[1]
            lines += [f"${section}", "1", f'"{name}"', "1", "0", "3", "0", str(width), str(len(values))]
            lines += _format_rows(tags, values)
            lines.append(f"$End{section}")
    _write_lines(path, lines)


# --------------------------------------------------------------------------
# VTK XML .vtu

_VTK_TETRA = 10
_VTK_TYPES: dict[str, type] = {
    "Int8": np.int8,
    "UInt8": np.uint8,
    "Int16": np.int16,
    "UInt16": np.uint16,
    "Int32": np.int32,
    "UInt32": np.uint32,
    "Int64": np.int64,
    "UInt64": np.uint64,
    "Float32": np.float32,
    "Float64": np.float64,
}
_VTK_NAMES = {np.dtype(t): name for name, t in _VTK_TYPES.items()}
# VTK's compressors available in the standard library (LZ4 is not).
_DECOMPRESSORS: dict[str, Callable[[], zlib._Decompress | lzma.LZMADecompressor]] = {
    "vtkZLibDataCompressor": zlib.decompressobj,
    "vtkLZMADataCompressor": lzma.LZMADecompressor,
}
_MAX_BLOCK = 1 << 40  # sanity bound on one block's announced size, bytes


@dataclass
class _Xml:
    """Parsed XML with the line numbers ElementTree does not keep."""

    root: ET.Element
    lines: dict[ET.Element, int]  # line of each start tag
    text_lines: dict[ET.Element, int]  # line where each element's text begins


@dataclass
class _VtuContext:
    path: PathLike
    xml: _Xml
    byte_order: Literal["<", ">"]
    header_dtype: np.dtype
    compressor: str | None  # the VTKFile compressor attribute, None if absent
    appended: bytes | None  # AppendedData content after the '_'
    appended_encoding: str | None


def read_vtu(path: PathLike) -> TetMeshData:
    """Read a VTK XML UnstructuredGrid (.vtu) file with one Piece.

    DataArrays may be ``ascii``, ``binary`` (base64, UInt32 or UInt64
    headers, optionally ``vtkZLibDataCompressor`` or ``vtkLZMADataCompressor``)
    or ``appended`` (raw or base64), little- or big-endian; LZ4 is not
    supported (not in the standard library). Cells of type VTK_TETRA (10) are kept,
    others ignored; cell data is filtered accordingly. Data arrays keep their
    VTK dtype; (n,) when NumberOfComponents is 1, else (n, k).

    Raises:
        MeshFormatError: malformed XML (with the parser's line), unsupported
            features, inconsistent arrays, or no tetrahedra. Problems inside
            binary payloads have ``line`` None.
    """
    with open(path, "rb") as f:
        raw = f.read()
    raw, appended = _split_appended(path, raw)
    xml = _parse_xml(path, raw)
    root = xml.root

    def error(element: ET.Element | None, reason: str) -> NoReturn:
        raise MeshFormatError(path, None if element is None else xml.lines[element], reason)

    if root.tag != "VTKFile":
        error(root, f"expected root element <VTKFile> (is this a VTK XML file?), got <{root.tag}>")
    if root.get("type") != "UnstructuredGrid":
        error(root, f"expected VTKFile type 'UnstructuredGrid', got {root.get('type')!r}")
    orders: dict[str, Literal["<", ">"]] = {"LittleEndian": "<", "BigEndian": ">"}
    headers = {"UInt32": np.uint32, "UInt64": np.uint64}
    byte_order = root.get("byte_order", "LittleEndian")
    header_type = root.get("header_type", "UInt32")
    compressor = root.get("compressor")
    if byte_order not in orders:
        error(root, f"unknown byte_order {byte_order!r} (expected LittleEndian or BigEndian)")
    if header_type not in headers:
        error(root, f"unknown header_type {header_type!r} (expected UInt32 or UInt64)")
    appended_element = root.find("AppendedData")
    ctx = _VtuContext(
        path=path,
        xml=xml,
        byte_order=orders[byte_order],
        header_dtype=np.dtype(headers[header_type]).newbyteorder(orders[byte_order]),
        compressor=compressor or None,
        appended=appended,
        appended_encoding=None if appended_element is None else appended_element.get("encoding", "raw"),
    )

    grid = root.find("UnstructuredGrid")
    if grid is None:
        error(root, "missing <UnstructuredGrid> element")
    pieces = grid.findall("Piece")
    if len(pieces) != 1:
        error(grid, f"expected exactly one <Piece>, found {len(pieces)}")
    piece = pieces[0]
    npoints = _int_attribute(ctx, piece, "NumberOfPoints")
    ncells = _int_attribute(ctx, piece, "NumberOfCells")

    points_array = _child_array(ctx, piece, "Points", None)
    points, point_line = _read_data_array(ctx, points_array, npoints, "points", components=3)
    points = points.astype(np.float64)
    _check_finite(path, points, lambda i: point_line(3 * i), lambda i: f"point {i}")

    conn_el = _child_array(ctx, piece, "Cells", "connectivity")
    offsets_el = _child_array(ctx, piece, "Cells", "offsets")
    types_el = _child_array(ctx, piece, "Cells", "types")
    # no VTK cell has more than 27 points (the triquadratic hexahedron)
    connectivity, conn_line = _read_data_array(ctx, conn_el, None, "connectivity", components=1,
                                               max_values=27 * ncells)
    offsets, offset_line = _read_data_array(ctx, offsets_el, ncells, "offsets", components=1)
    types, _ = _read_data_array(ctx, types_el, ncells, "types", components=1)
    for element, array in ((conn_el, connectivity), (offsets_el, offsets), (types_el, types)):
        if array.dtype.kind not in "iu":
            error(element, f"DataArray {element.get('Name')!r} must have an integer type, got {element.get('type')!r}")
    connectivity = connectivity.astype(np.int64)
    offsets = offsets.astype(np.int64)
    starts = np.concatenate([[0], offsets[:-1]])
    bad = np.flatnonzero((offsets < starts) | (offsets > len(connectivity)))
    if bad.size:
        c = int(bad[0])
        raise MeshFormatError(
            path,
            offset_line(c),
            f"offset {offsets[c]} of cell {c} is not between the previous offset {starts[c]} "
            f"and the connectivity length {len(connectivity)}",
        )
    is_tet = types == _VTK_TETRA
    if not is_tet.any():
        found = ", ".join(map(str, np.unique(types).tolist())) or "none"
        error(piece, f"no tetrahedra (VTK_TETRA = 10) among the {ncells} cells; cell types found: {found}")
    sizes = offsets - starts
    bad = np.flatnonzero(is_tet & (sizes != 4))
    if bad.size:
        c = int(bad[0])
        raise MeshFormatError(path, offset_line(c), f"cell {c} is a VTK_TETRA with {sizes[c]} points, expected 4")
    tet_cells = np.flatnonzero(is_tet)
    flat_index = starts[tet_cells][:, None] + np.arange(4)
    tets = connectivity[flat_index]
    bad = np.flatnonzero(((tets < 0) | (tets >= npoints)).ravel())
    if bad.size:
        k = int(flat_index.ravel()[bad[0]])
        raise MeshFormatError(
            path,
            conn_line(k),
            f"point index {connectivity[k]} out of range 0..{npoints - 1} in cell {int(tet_cells[bad[0] // 4])}",
        )

    point_data = _read_attribute_arrays(ctx, piece.find("PointData"), npoints, "points")
    cell_data = {
        name: values[is_tet]
        for name, values in _read_attribute_arrays(ctx, piece.find("CellData"), ncells, "cells").items()
    }
    return _mesh(points, tets, point_data, cell_data)


def _split_appended(path: PathLike, raw: bytes) -> tuple[bytes, bytes | None]:
    """Cut the AppendedData payload out of the document.

    Raw appended data is arbitrary binary and not well-formed XML, so the
    XML parser only ever sees an empty ``<AppendedData ...></AppendedData>``;
    line numbers before it are unchanged.
    """
    start = raw.find(b"<AppendedData")
    if start < 0:
        return raw, None
    tag_end = raw.find(b">", start)
    end = raw.rfind(b"</AppendedData>")
    line = raw.count(b"\n", 0, start) + 1
    if tag_end < 0 or end < tag_end:
        raise MeshFormatError(path, line, "<AppendedData> is not closed")
    underscore = raw.find(b"_", tag_end, end)
    if underscore < 0 or raw[tag_end + 1 : underscore].strip():
        raise MeshFormatError(path, line, "AppendedData content must start with '_'")
    return raw[: tag_end + 1] + raw[end:], raw[underscore + 1 : end]


def _parse_xml(path: PathLike, raw: bytes) -> _Xml:
    # expat directly, because ElementTree does not record line numbers.
    parser = expat.ParserCreate()
    stack: list[ET.Element] = []
    roots: list[ET.Element] = []
    chunks: dict[ET.Element, list[str]] = {}
    xml = _Xml(root=ET.Element("none"), lines={}, text_lines={})

    def start(name: str, attributes: dict[str, str]) -> None:
        element = ET.Element(name, attributes)
        (stack[-1].append if stack else roots.append)(element)
        xml.lines[element] = parser.CurrentLineNumber
        chunks[element] = []
        stack.append(element)

    def end(name: str) -> None:
        element = stack.pop()
        element.text = "".join(chunks.pop(element))

    def text(data: str) -> None:
        # expat reports character data only inside the root element.
        element = stack[-1]
        xml.text_lines.setdefault(element, parser.CurrentLineNumber)
        chunks[element].append(data)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = text
    try:
        parser.Parse(raw, True)
    except expat.ExpatError as e:
        reason = f"malformed XML: {expat.ErrorString(e.code)} (column {e.offset + 1})"
        raise MeshFormatError(path, e.lineno, reason) from e
    xml.root = roots[0]
    return xml


def _int_attribute(ctx: _VtuContext, element: ET.Element, name: str, default: int | None = None) -> int:
    value = element.get(name)
    if value is None and default is not None:
        return default
    try:
        number = int(value) if value is not None else -1
    except ValueError:
        number = -1
    if not 0 <= number <= _INT64_MAX:
        raise MeshFormatError(
            ctx.path,
            ctx.xml.lines[element],
            f"<{element.tag}> needs a non-negative integer attribute {name}, got {value!r}",
        )
    return number


def _child_array(ctx: _VtuContext, piece: ET.Element, parent: str, name: str | None) -> ET.Element:
    """The DataArray under ``parent`` called ``name`` (None: the first one)."""
    container = piece.find(parent)
    if container is None:
        raise MeshFormatError(ctx.path, ctx.xml.lines[piece], f"<Piece> has no <{parent}> element")
    for array in container.findall("DataArray"):
        if name is None or array.get("Name") == name:
            return array
    wanted = "a <DataArray>" if name is None else f'a <DataArray Name="{name}">'
    raise MeshFormatError(ctx.path, ctx.xml.lines[container], f"<{parent}> has no {wanted}")


def _read_attribute_arrays(ctx: _VtuContext, container: ET.Element | None, rows: int, what: str) -> ArrayDict:
    arrays: ArrayDict = {}
    if container is None:
        return arrays
    for element in container.findall("DataArray"):
        name = element.get("Name")
        if not name:
            raise MeshFormatError(ctx.path, ctx.xml.lines[element], f"<DataArray> in <{container.tag}> has no Name")
        if name in arrays:
            raise MeshFormatError(
                ctx.path, ctx.xml.lines[element], f"duplicate array name {name!r} in <{container.tag}>"
            )
        arrays[name] = _read_data_array(ctx, element, rows, what)[0]
    return arrays


def _read_data_array(
    ctx: _VtuContext, element: ET.Element, rows: int | None, what: str, components: int | None = None,
    max_values: int | None = None,
) -> tuple[np.ndarray, LineOf]:
    """Decode one DataArray.

    Returns the values, shape (rows,) or (rows, k) for k components (flat
    when ``rows`` is None), in native byte order, and a function mapping a
    flat value index to its line (None inside binary payloads).
    ``components``, if given, is the required NumberOfComponents. ``max_values`` bounds a flat
    array's size: with it (or ``rows``) a binary header announcing more data is refused before
    anything is decompressed.
    """
    name = element.get("Name", what)
    line = ctx.xml.lines[element]

    def error(reason: str, at: int | None = line) -> NoReturn:
        raise MeshFormatError(ctx.path, at, f"DataArray {name!r}: {reason}")

    type_name = element.get("type")
    if type_name not in _VTK_TYPES:
        error(f"unsupported type {type_name!r} (supported: {', '.join(_VTK_TYPES)})")
    dtype = np.dtype(_VTK_TYPES[type_name])
    width = _int_attribute(ctx, element, "NumberOfComponents", default=1)
    if width == 0 or (components is not None and width != components):
        error(f"NumberOfComponents must be {components or 'at least 1'}, got {width}")
    fmt = element.get("format", "ascii")
    if fmt == "ascii":
        text = element.text or ""
        line_of = _token_line_function(ctx.xml.text_lines.get(element, line), text)
        values = _to_array(ctx.path, text.split(), dtype.type, f"DataArray {name!r}", line_of)
    elif fmt in ("binary", "appended"):
        if ctx.compressor is not None and ctx.compressor not in _DECOMPRESSORS:
            supported = ", ".join(_DECOMPRESSORS)
            error(f"unsupported compressor {ctx.compressor!r} (supported: {supported})", ctx.xml.lines[ctx.xml.root])
        line_of = _no_line
        stream: bytes | memoryview
        if fmt == "binary":
            stream = _base64_stream("".join((element.text or "").split()), ctx, error)
        else:
            if ctx.appended is None:
                error("format is 'appended' but the file has no <AppendedData>")
            offset = _int_attribute(ctx, element, "offset")
            if ctx.appended_encoding == "raw":
                stream = memoryview(ctx.appended)[offset:]
            elif ctx.appended_encoding == "base64":
                stream = _base64_stream(ctx.appended[offset:].decode("ascii", "replace"), ctx, error)
            else:
                error(f"unknown AppendedData encoding {ctx.appended_encoding!r}")
        most = rows * width if rows is not None else max_values
        payload = _unpack_binary(stream, ctx, error, None if most is None else most * dtype.itemsize)
        if len(payload) % dtype.itemsize:
            error(f"binary payload of {len(payload)} bytes is not a multiple of the {type_name} size", None)
        values = np.frombuffer(payload, dtype=dtype.newbyteorder(ctx.byte_order)).astype(dtype)
    else:
        error(f"unknown format {fmt!r} (expected ascii, binary or appended)")
    if rows is None:
        return values, line_of
    if values.size != rows * width:
        error(f"has {values.size} values, expected {rows * width} ({rows} {what} x {width} components)")
    return (values if width == 1 else values.reshape(rows, width)), line_of


def _no_line(index: int) -> None:
    """Binary payloads have no meaningful line per value."""
    return None


def _token_line_function(first_line: int, text: str) -> LineOf:
    def line_of(index: int) -> int:
        # Only used to report errors, so rescanning the text is fine.
        match = next(itertools.islice(re.finditer(r"\S+", text), index, None))
        return first_line + text.count("\n", 0, match.start())

    return line_of


def _base64_stream(text: str, ctx: _VtuContext, error: Callable[..., NoReturn]) -> bytes:
    """Decode a base64 DataArray payload into ``header + data`` bytes.

    VTK encodes the header and the data as two separate base64 runs (so
    padding may appear in the middle); some writers encode both in one run.
    Both are accepted: after the header's characters, a '=' tells which.
    Trailing characters (other appended arrays) are ignored.
    """
    size = ctx.header_dtype.itemsize

    def decode(chars: str) -> bytes:
        try:
            return base64.b64decode(chars, validate=True)
        except (binascii.Error, ValueError) as e:
            error(f"invalid base64 data ({e})", None)

    def prefix(nbytes: int) -> bytes:
        decoded = decode(text[: 4 * math.ceil(nbytes / 3)])[:nbytes]
        if len(decoded) < nbytes:
            error("binary payload is truncated (header incomplete)", None)
        return decoded

    header_bytes = size
    if ctx.compressor:
        header_bytes = (3 + int(np.frombuffer(prefix(size), ctx.header_dtype)[0])) * size
    header = prefix(header_bytes)
    values = np.frombuffer(header, ctx.header_dtype).tolist()  # Python ints: no overflow
    data_bytes = sum(values[3:]) if ctx.compressor else values[0]
    header_chars = 4 * math.ceil(header_bytes / 3)
    if header_bytes % 3 and text[header_chars - 1 : header_chars] == "=":
        return header + decode(text[header_chars : header_chars + 4 * math.ceil(data_bytes / 3)])
    total = header_bytes + data_bytes
    return decode(text[: 4 * math.ceil(total / 3)])[:total]


def _unpack_binary(stream: bytes | memoryview, ctx: _VtuContext, error: Callable[..., NoReturn],
                   max_bytes: int | None = None) -> bytes:
    """Strip the VTK binary header and decompress: returns the raw values.

    Uncompressed layout: ``[nbytes] data``. Compressed layout: ``[nblocks,
    block_size, last_block_size, compressed_size_1..n] block_1..block_n``;
    last_block_size 0 means the last block is full.
    """
    size = ctx.header_dtype.itemsize

    def header(count: int) -> list[int]:
        if len(stream) < count * size:
            error("binary payload is truncated (header incomplete)", None)
        return np.frombuffer(stream[: count * size], ctx.header_dtype).tolist()

    if ctx.compressor is None:
        nbytes = header(1)[0]
        if len(stream) < size + nbytes:
            error(f"binary payload is truncated: header announces {nbytes} bytes, {len(stream) - size} present", None)
        return bytes(stream[size : size + nbytes])
    nblocks = header(1)[0]
    if 3 + nblocks > len(stream) // size:
        error(f"binary header announces {nblocks} compressed blocks, more than the payload can hold", None)
    values = header(3 + nblocks)
    block_size, last_size, compressed_sizes = values[1], values[2], values[3:]
    announced = block_size * max(nblocks - 1, 0) + (last_size or block_size) * (nblocks > 0)
    if max_bytes is not None and announced > max_bytes:
        error(f"binary header announces {announced:,} bytes of data where the array holds at most "
              f"{max_bytes:,}", None)
    position = (3 + nblocks) * size
    blocks = []
    for i, compressed_size in enumerate(compressed_sizes):
        chunk = stream[position : position + compressed_size]
        if len(chunk) < compressed_size:
            error(f"compressed block {i} is truncated", None)
        expected = last_size if i == nblocks - 1 and last_size else block_size
        decompressor = _DECOMPRESSORS[ctx.compressor]()
        try:
            # Bounded output: a corrupt header cannot make us inflate gigabytes.
            block = decompressor.decompress(chunk, min(expected, _MAX_BLOCK) + 1)
        except (zlib.error, lzma.LZMAError) as e:
            error(f"decompression of block {i} failed ({e})", None)
        if not decompressor.eof or len(block) != expected:
            error(f"compressed block {i} does not decompress to the {expected} bytes its header announces", None)
        blocks.append(block)
        position += compressed_size
    return b"".join(blocks)


def write_vtu(
    path: PathLike,
    points: np.ndarray,
    tets: np.ndarray,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write an ASCII VTK XML UnstructuredGrid (.vtu), readable by ParaView.

    Points are Float64, connectivity/offsets Int64, types UInt8 (all 10).
    Data arrays keep their numpy dtype (bool is written as UInt8) and get
    NumberOfComponents = k for (n, k) arrays.

    Args:
        points: (n, 3) coordinates in metres.
        tets: (m, 4) 0-based vertex indices.
        point_data: optional name -> (n,) or (n, k) arrays.
        cell_data: optional name -> (m,) or (m, k) arrays.

    Raises:
        ValueError: bad shapes or dtypes VTK cannot store (e.g. float16).
    """
    pts, cells, nodal, elemental = _prepare_write(points, tets, point_data, cell_data)
    for kind, data in (("point_data", nodal), ("cell_data", elemental)):
        for name, values in data.items():
            if values.dtype.newbyteorder("=") not in _VTK_NAMES:
                raise ValueError(f"{kind}[{name!r}] has dtype {values.dtype}, which VTK cannot store")
    m = len(cells)
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "  <UnstructuredGrid>",
        f'    <Piece NumberOfPoints="{len(pts)}" NumberOfCells="{m}">',
    ]
    for section, data in (("PointData", nodal), ("CellData", elemental)):
        lines.append(f"      <{section}>")
        for name, values in data.items():
            lines += _vtu_array(name, values)
        lines.append(f"      </{section}>")
    lines += ["      <Points>", *_vtu_array("Points", pts), "      </Points>", "      <Cells>"]
    lines += _vtu_array("connectivity", cells.ravel())
    lines += _vtu_array("offsets", np.arange(4, 4 * m + 1, 4, dtype=np.int64))
    lines += _vtu_array("types", np.full(m, _VTK_TETRA, dtype=np.uint8))
    lines += ["      </Cells>", "    </Piece>", "  </UnstructuredGrid>", "</VTKFile>"]
    _write_lines(path, lines)


def _vtu_array(name: str, values: np.ndarray) -> list[str]:
    components = 1 if values.ndim == 1 else values.shape[1]
    type_name = _VTK_NAMES[values.dtype.newbyteorder("=")]
    head = (
        f'        <DataArray type="{type_name}" Name={quoteattr(name)} '
        f'NumberOfComponents="{components}" format="ascii">'
    )
    body = ["          " + row for row in _format_rows(values)]
    return [head, *body, "        </DataArray>"]


# --------------------------------------------------------------------------
# Medit .mesh

# Values per entry of the sections that are skipped (Dimension 3).
_MEDIT_SKIPPED = {
    "edges": 3,
    "triangles": 4,
    "quadrilaterals": 5,
    "pyramids": 6,
    "prisms": 7,
    "pentahedra": 7,
    "hexahedra": 9,
    "corners": 1,
    "ridges": 1,
    "requiredvertices": 1,
    "requirededges": 1,
    "requiredtriangles": 1,
    "requiredquadrilaterals": 1,
    "normals": 3,
    "tangents": 3,
    "normalatvertices": 2,
    "tangentatvertices": 2,
    "normalattrianglevertices": 3,
    "tangentatedgesvertices": 3,
}


class _MeditTokens:
    """Whitespace-separated tokens of a .mesh file ('#' starts a comment),
    with the line of each token."""

    def __init__(self, path: PathLike, text: str) -> None:
        self.path = path
        self.tokens: list[str] = []
        counts = []
        lines = text.split("\n")
        for line in lines:
            words = line.split("#", 1)[0].split()
            self.tokens.extend(words)
            counts.append(len(words))
        self.ends = np.cumsum(counts)
        self.last_line = max(1, len(lines) - (lines[-1] == ""))
        self.pos = 0

    def line_of(self, index: int) -> int:
        return int(np.searchsorted(self.ends, index, side="right")) + 1

    def error(self, index: int, reason: str) -> NoReturn:
        line = self.line_of(index) if index < len(self.tokens) else self.last_line
        raise MeshFormatError(self.path, line, reason)

    def take(self, count: int, context: str) -> tuple[list[str], int]:
        """The next ``count`` tokens and the index of the first one."""
        start = self.pos
        if start + count > len(self.tokens):
            self.error(len(self.tokens), f"unexpected end of file in {context}")
        self.pos += count
        return self.tokens[start : self.pos], start

    def count(self, context: str) -> int:
        """A non-negative integer: a version, dimension or entry count."""
        (token,), index = self.take(1, context)
        try:
            value = int(token)
        except ValueError:
            value = -1
        if not 0 <= value <= _INT64_MAX:
            self.error(index, f"expected an integer >= 0 after {_excerpt(context)}, got {_excerpt(token)}")
        return value

    def table(self, count: int, dtypes: list[type], context: str) -> tuple[list[np.ndarray], int]:
        """``count`` entries, one token per dtype each: returns the columns
        and the index of the first token."""
        width = len(dtypes)
        words, start = self.take(count * width, context)
        columns = [
            _to_array(self.path, words[c::width], dtype, context, self._column_line(start, width, c))
            for c, dtype in enumerate(dtypes)
        ]
        return columns, start

    def _column_line(self, start: int, width: int, column: int) -> LineOf:
        return lambda i: self.line_of(start + width * i + column)


def read_medit(path: PathLike) -> TetMeshData:
    """Read an ASCII Medit .mesh file (MeshVersionFormatted 1 or 2, Dimension 3).

    Vertices and Tetrahedra are kept (1-based indices in the file); other
    known sections (Triangles, Edges, Corners, ...) are skipped. The
    references are returned as int64 ``point_data["medit:ref"]`` and
    ``cell_data["medit:ref"]``.

    Raises:
        MeshFormatError: malformed file, unknown keyword, missing End, or no
            tetrahedra; ``line`` is that of the offending token.
    """
    tokens = _MeditTokens(path, _read_text(path))
    if not tokens.tokens:
        tokens.error(0, "empty file, expected 'MeshVersionFormatted'")
    if tokens.tokens[0].lower() != "meshversionformatted":
        tokens.error(0, f"expected 'MeshVersionFormatted' (is this a Medit file?), got {_excerpt(tokens.tokens[0])}")
    tokens.pos = 1
    version_index = tokens.pos
    if tokens.count("MeshVersionFormatted") not in (1, 2):
        version = tokens.tokens[version_index]
        tokens.error(version_index, f"unsupported MeshVersionFormatted {version} (supported: 1, 2)")

    dimension = None
    vertices: tuple[list[np.ndarray], int] | None = None
    tetrahedra: tuple[list[np.ndarray], int] | None = None
    while True:
        if tokens.pos >= len(tokens.tokens):
            tokens.error(tokens.pos, "missing 'End' keyword at end of file")
        keyword_index = tokens.pos
        keyword = tokens.tokens[keyword_index]
        key = keyword.lower()
        tokens.pos += 1
        if key == "end":
            break
        if key == "dimension":
            dimension_index = tokens.pos
            dimension = tokens.count("Dimension")
            if dimension != 3:
                tokens.error(dimension_index, f"only 3-D meshes are supported, got Dimension {dimension}")
            continue
        if key in ("vertices", "tetrahedra", *_MEDIT_SKIPPED) and dimension is None:
            tokens.error(keyword_index, f"'{keyword}' before 'Dimension'")
        if key in ("vertices", "tetrahedra") and (vertices if key == "vertices" else tetrahedra) is not None:
            tokens.error(keyword_index, f"duplicate '{keyword}' section")
        if key == "vertices":
            # x y z ref
            vertices = tokens.table(tokens.count(keyword), [np.float64] * 3 + [np.int64], keyword)
        elif key == "tetrahedra":
            # four 1-based vertex indices, ref
            tetrahedra = tokens.table(tokens.count(keyword), [np.int64] * 5, keyword)
        elif key == "tetrahedrap2":
            tokens.error(keyword_index, "second-order tetrahedra are not supported (TetrahedraP2)")
        elif key in _MEDIT_SKIPPED:
            tokens.take(tokens.count(keyword) * _MEDIT_SKIPPED[key], keyword)
        elif re.fullmatch(r"[-+.\deE]+", keyword):
            reason = f"expected a keyword, got the number {_excerpt(keyword)} (entry count too small?)"
            tokens.error(keyword_index, reason)
        else:
            tokens.error(keyword_index, f"unknown keyword {_excerpt(keyword)}")
    end_index = keyword_index

    if vertices is None:
        tokens.error(end_index, "no 'Vertices' section")
    if tetrahedra is None or len(tetrahedra[0][0]) == 0:
        where = end_index if tetrahedra is None else tetrahedra[1] - 1  # 'End', or the count 0
        tokens.error(where, "no tetrahedra ('Tetrahedra' section missing or empty)")
    (vertex_columns, vertex_start), (tet_columns, tet_start) = vertices, tetrahedra
    points = np.column_stack(vertex_columns[:3])
    _check_finite(path, points, lambda i: tokens.line_of(vertex_start + 4 * i), lambda i: f"vertex {i + 1}")
    tets = np.column_stack(tet_columns[:4]) - 1
    n = len(points)
    bad = np.flatnonzero(((tets < 0) | (tets >= n)).ravel())
    if bad.size:
        index = tet_start + 5 * (int(bad[0]) // 4) + int(bad[0]) % 4
        tet = int(bad[0]) // 4 + 1
        tokens.error(index, f"vertex index {tokens.tokens[index]} out of range 1..{n} in tetrahedron {tet}")
    return _mesh(
        points,
        tets,
        {"medit:ref": vertex_columns[3]},
        {"medit:ref": tet_columns[4]},
    )


def write_medit(
    path: PathLike,
    points: np.ndarray,
    tets: np.ndarray,
    point_data: Mapping[str, np.ndarray] | None = None,
    cell_data: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write an ASCII Medit .mesh file (MeshVersionFormatted 2, Dimension 3).

    The only data Medit can store are integer references: optional (n,)
    ``point_data["medit:ref"]`` and (m,) ``cell_data["medit:ref"]``
    (default 0).

    Args:
        points: (n, 3) coordinates in metres.
        tets: (m, 4) 0-based vertex indices (written 1-based).

    Raises:
        ValueError: bad shapes, or data other than integer ``medit:ref``.
    """
    pts, cells, nodal, elemental = _prepare_write(points, tets, point_data, cell_data)
    refs = []
    for kind, data, rows in (("point_data", nodal, len(pts)), ("cell_data", elemental, len(cells))):
        others = sorted(set(data) - {"medit:ref"})
        if others:
            raise ValueError(f"Medit files can only store integer 'medit:ref' labels; {kind} has {others}")
        ref = data.get("medit:ref", np.zeros(rows, dtype=np.int64))
        if ref.ndim != 1 or ref.dtype.kind not in "iu":
            raise ValueError(f"{kind}['medit:ref'] must be a 1-D integer array, got {ref.dtype} {ref.shape}")
        refs.append(ref)
    lines = ["MeshVersionFormatted 2", "", "Dimension 3", "", "Vertices", str(len(pts))]
    lines += _format_rows(pts, refs[0])
    lines += ["", "Tetrahedra", str(len(cells))]
    lines += _format_rows(cells + 1, refs[1])
    lines += ["", "End"]
    _write_lines(path, lines)
