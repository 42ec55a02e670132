"""Where pliant's shipped data (meshes, robot descriptions) lives."""

from __future__ import annotations

from pathlib import Path

__all__ = ["meshes_dir", "mesh_path"]


def meshes_dir() -> Path:
    """The folder of pliant's meshes: inside an installed wheel, or ``meshes/`` of a checkout."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "meshes", here.parent.parent / "meshes"):
        if (candidate / "README.md").is_file():
            return candidate
    raise FileNotFoundError(
        f"pliant's meshes folder was not found next to {here} nor in the source checkout; "
        "reinstall pliant (pip install .) or run from a checkout"
    )


def mesh_path(name: str) -> Path:
    """Path of a shipped mesh file, e.g. ``mesh_path("bar_320x30x30.msh")``."""
    path = meshes_dir() / name
    if not path.is_file():
        available = sorted(p.name for p in meshes_dir().iterdir() if p.is_file())
        raise FileNotFoundError(f"no shipped mesh named {name!r}; available: {', '.join(available)}")
    return path
