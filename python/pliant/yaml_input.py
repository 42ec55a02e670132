"""Reading pliant's YAML input files (posing sequences, scene files) safely and with line numbers.

Every error names the file and the line of the offending key or value. Files are bounded in size,
alias expansion is counted before anything is built (an alias "bomb" is refused, not expanded),
and only plain-data tags are read (no ``!!python/...``, no custom tags). Each reader passes its
own error class (a ValueError), so its callers can tell its errors apart.
"""

from __future__ import annotations

from pathlib import Path

from functools import partial

import numpy as np
import yaml

#: Largest input file read, and most YAML nodes it may expand to through aliases: a posing
#: session is a few hundred steps; these bounds stop an alias "bomb" before it takes the memory.
MAX_FILE_BYTES = 16 * 2**20
MAX_YAML_NODES = 200_000
#: Tags whose values safe YAML builds as plain data; anything else (``!!python/...``, custom
#: ``!seconds``) is refused with its line.
_PLAIN_TAGS = {"tag:yaml.org,2002:" + t for t in ("str", "int", "float", "bool", "null", "map", "seq", "timestamp")}


def fail(path, node, msg, error=ValueError):
    """Raise ``error`` with "FILE:LINE: msg" (line of ``node``; 0 without one)."""
    line = node.start_mark.line + 1 if node is not None else 0
    raise error(f"{path}:{line}: {msg}")


def read_document(path, what: str, error=ValueError):
    """The composed YAML root node of a file (None for an empty one), after the size, encoding,
    tag and alias checks. ``what`` names the kind of file in messages ("a sequence file")."""
    path = str(path)
    if Path(path).is_dir():
        raise error(f"{path}: is a directory, not {what}")
    size = Path(path).stat().st_size
    if size > MAX_FILE_BYTES:
        raise error(f"{path}: {size:,} bytes; {what} is at most {MAX_FILE_BYTES:,}")
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start})") from None
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        raise error(f"{path}:{mark.line + 1 if mark else 0}: malformed YAML: {getattr(e, 'problem', e)}") from None
    except RecursionError:
        raise error(f"{path}: YAML nested too deeply") from None
    if root is not None:
        check_nodes(path, root, what, error)
    return root


def read_mapping(path, what: str, top: str, error=ValueError):
    """(root node, {key: (key node, value node)}) of a file whose document is a mapping: ``what``
    names the kind of file ("a study file"), ``top`` its top level in messages ("the study"). An
    empty file is refused."""
    root = read_document(path, what, error)
    if root is None:
        raise error(f"{path}:1: empty {what.split(' ', 1)[-1]}")
    return root, mapping(path, root, top, error)


def check_nodes(path, root, what: str = "the file", error=ValueError) -> None:
    """Refuse tags that are not plain data, recursive aliases, and documents whose aliases expand
    to more than MAX_YAML_NODES nodes, counting each alias' expansion without building it."""
    size: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if isinstance(node, yaml.MappingNode):
            children = [c for pair in node.value for c in pair]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        else:
            children = []
        if children_done:
            open_nodes.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in children)
            if size[key] > MAX_YAML_NODES:
                fail(path, node, f"YAML aliases expand this value to more than {MAX_YAML_NODES:,} nodes", error)
            continue
        if key in size:
            continue
        if node.tag not in _PLAIN_TAGS:
            fail(path, node, f"unsupported YAML tag {node.tag!r}: {what} holds plain values only", error)
        open_nodes.add(key)
        stack.append((node, True))
        for c in children:
            if id(c) in open_nodes:
                fail(path, c, "recursive YAML alias (a value that contains itself)", error)
            if id(c) not in size:
                stack.append((c, False))


def value(node):
    """The plain Python value of a node (None for None)."""
    return yaml.safe_load(yaml.serialize(node)) if node is not None else None


def scalar(node):
    """value(node), except that an unquoted number YAML 1.1 reads as a string (1e-3, without a
    dot) is the number it plainly is."""
    v = value(node)
    if isinstance(v, str) and isinstance(node, yaml.ScalarNode) and node.style is None:
        try:
            v = float(v)
        except ValueError:
            pass
    return v


def number(path, node, what, positive=False, error=ValueError) -> float:
    v = scalar(node)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v <= 0):
        fail(path, node, f"{what} must be a {'positive ' if positive else ''}finite number, got {v!r}", error)
    return float(v)


def point(path, node, what, error=ValueError) -> np.ndarray:
    v = value(node)
    if not isinstance(v, list) or len(v) != 3 or not all(isinstance(c, (int, float)) and not isinstance(c, bool)
                                                         and np.isfinite(c) for c in v):
        fail(path, node, f"{what} must be 3 finite numbers [x, y, z] in metres, got {v!r}", error)
    return np.array(v, dtype=np.float64)


def mapping(path, node, what, error=ValueError) -> dict:
    """{key: (key node, value node)} of a mapping node; duplicate keys refused."""
    if not isinstance(node, yaml.MappingNode):
        fail(path, node, f"{what} must be a mapping", error)
    items = {}
    for k, v in node.value:
        if k.value in items:
            fail(path, k, f"duplicate key {k.value!r} in {what} (first on line {items[k.value][0].start_mark.line + 1})",
                 error)
        items[k.value] = (k, v)
    return items


def check_keys(path, items, allowed, what, error=ValueError) -> None:
    for key, (knode, _) in items.items():
        if key not in allowed:
            fail(path, knode, f"unknown key {key!r} in {what} (expected one of: {', '.join(sorted(allowed))})", error)


def file_path(path, node, what, error=ValueError) -> str:
    """A file named by a scalar node, relative to the YAML file's folder; it must exist."""
    v = value(node)
    if not isinstance(v, str):
        fail(path, node, f"{what} must be a file path, got {v!r}", error)
    f = Path(v) if Path(v).is_absolute() else Path(path).parent / v
    if not f.is_file():
        fail(path, node, f"{what} file {str(f)!r} does not exist", error)
    return str(f)


def raising(error):
    """The readers above with their ``error`` fixed, for one file format's module:
    (fail, number, point, mapping, check_keys, file_path)."""
    return tuple(partial(f, error=error) for f in (fail, number, point, mapping, check_keys, file_path))
