"""Where a URDF's mesh files are: ``package://NAME/...``, ``file://...`` and relative paths.

ROS finds a package through its install space; pliant has none, so a ``package://NAME/rest``
URI is looked up, in this order:

1. in each folder of the ``ROS_PACKAGE_PATH`` variable (``os.pathsep``-separated, as ROS 1
   writes it) and of ``PLIANT_PACKAGE_PATH`` (the same format, for users without ROS): the
   folder itself when it is the package ``NAME``, or its sub-folder ``NAME``;
2. in the URDF's folder and each folder above it: the folder itself when it is named ``NAME`` or
   has a ``package.xml`` naming ``NAME``, its sub-folder ``NAME``, and last the folder as the
   package root under another name (a copied description: ``rest`` relative to it).

The first candidate that exists as a file wins.
"""

from __future__ import annotations

import os
import re
from os import PathLike
from pathlib import Path

__all__ = ["resolve_mesh_path", "package_search_path"]

_PACKAGE_NAME = re.compile(r"<name>\s*([^<\s]+)\s*</name>")


def package_search_path() -> list[Path]:
    """The folders named by ``ROS_PACKAGE_PATH`` and then ``PLIANT_PACKAGE_PATH``."""
    folders = []
    for var in ("ROS_PACKAGE_PATH", "PLIANT_PACKAGE_PATH"):
        folders += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    return folders


def _package_xml_name(folder: Path) -> str | None:
    try:
        match = _PACKAGE_NAME.search((folder / "package.xml").read_text(errors="replace"))
    except OSError:
        return None
    return match.group(1) if match else None


def _package_candidates(name: str, rest: str, urdf_dir: Path | None) -> list[Path]:
    out = []
    for folder in package_search_path():
        out += [folder / rest] if folder.name == name else []
        out.append(folder / name / rest)
    if urdf_dir is not None:
        ancestors = [urdf_dir, *urdf_dir.parents]
        for folder in ancestors:
            if folder.name == name or _package_xml_name(folder) == name:
                out.append(folder / rest)
            out.append(folder / name / rest)
        out += [folder / rest for folder in ancestors]
    return out


def resolve_mesh_path(filename: str, urdf_path: str | PathLike | None = None) -> Path:
    """The file a URDF ``<mesh filename=...>`` names. ``urdf_path`` is the URDF file (relative
    paths and the upward package search start at its folder). Raises FileNotFoundError listing
    the places searched."""
    urdf_dir = Path(urdf_path).resolve().parent if urdf_path is not None else None
    if filename.startswith("package://"):
        name, _, rest = filename[len("package://"):].partition("/")
        if not name or not rest:
            raise FileNotFoundError(f"mesh URI {filename!r} is not of the form package://NAME/path")
        candidates = _package_candidates(name, rest, urdf_dir)
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://"):])]
    else:
        path = Path(filename)
        candidates = [path if path.is_absolute() or urdf_dir is None else urdf_dir / path]
    for c in candidates:
        if c.is_file():
            return c
    searched = ", ".join(dict.fromkeys(str(c) for c in candidates))
    raise FileNotFoundError(f"mesh {filename!r} not found (searched: {searched}; for package:// URIs set "
                            "ROS_PACKAGE_PATH or PLIANT_PACKAGE_PATH to the folder holding the package)")
