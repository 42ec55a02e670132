"""Regenerates pliant's shipped meshes (``pliant mesh``) with its own generators.

The shipped files are the output of exactly these calls, so anyone can re-create or vary them.
"""

from __future__ import annotations

from pathlib import Path

from .mesh import (DEFAULT_BAR_FILE, DEFAULT_FRAME_FILE, make_bar, make_bar_with_insert, make_box, make_ring,
                   make_square_frame, make_u_part, save_mesh)

#: name -> (generator, description), the recipes of meshes/README.md
RECIPES = {
    DEFAULT_BAR_FILE: (
        lambda: make_bar(cells_across=3),
        "make_bar(cells_across=3): make_box(size=[0.32, 0.03, 0.03], cells=[27, 3, 3])",
    ),
    "bar_320x30x30_fine.msh": (
        lambda: make_bar(cells_across=6),
        "make_bar(cells_across=6): make_box(size=[0.32, 0.03, 0.03], cells=[54, 6, 6])",
    ),
    DEFAULT_FRAME_FILE: (
        lambda: make_square_frame(0.33, 0.03, 0.015, cells_across=3, layers=2),
        "make_square_frame(outer_size=0.33, bar_width=0.03, thickness=0.015, cells_across=3, layers=2)",
    ),
    # example objects other than bars, each with a scene file beside it (objects/*.yaml)
    "objects/u_part.msh": (
        lambda: make_u_part(span=0.30, arm_length=0.15, width=0.03, thickness=0.02, cell=0.01),
        "make_u_part(span=0.30, arm_length=0.15, width=0.03, thickness=0.02, cell=0.01)",
    ),
    "objects/ring.msh": (
        lambda: make_ring(radius=0.15, width=0.02, thickness=0.02, segments=96, cells_across=2),
        "make_ring(radius=0.15, width=0.02, thickness=0.02, segments=96, cells_across=2)",
    ),
    "objects/plate.msh": (
        lambda: make_box(size=[0.32, 0.08, 0.01], cells=[32, 8, 1]),
        "make_box(size=[0.32, 0.08, 0.01], cells=[32, 8, 1])",
    ),
    "objects/bar_with_insert.msh": (
        lambda: make_bar_with_insert(insert_length=0.08, cells_across=3),
        "make_bar_with_insert(insert_length=0.08, cells_across=3): the bar, its middle 83 mm region insert",
    ),
}


def add_arguments(p) -> None:
    p.add_argument("--out", metavar="DIR", help="output folder (default: pliant's meshes folder)")


def main(args) -> int:
    from .data import meshes_dir

    out = Path(args.out) if args.out else meshes_dir()
    out.mkdir(parents=True, exist_ok=True)
    for name, (make, recipe) in RECIPES.items():
        mesh = make()
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        save_mesh(out / name, mesh)
        print(f"{out / name}: {mesh.num_nodes} nodes, {mesh.num_tets} tets  <- {recipe}")
    return 0
