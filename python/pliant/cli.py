"""The ``pliant`` command.

Exit codes: 0 success, 1 the computation ran but failed (e.g. statics did not converge),
2 bad arguments or bad input files (reported in one line, without a traceback).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """A user mistake: reported in one line, exit code 2."""


def _default_bar_body(mesh_path: str | None, cells_across: int | None):
    import pliant

    if mesh_path is not None and cells_across is not None:
        raise UsageError("--mesh and --cells-across are exclusive")
    if mesh_path is not None:
        mesh = pliant.load_mesh(mesh_path)
    elif cells_across is not None:
        if cells_across < 1:
            raise UsageError("--cells-across must be >= 1")
        mesh = pliant.make_bar(cells_across)
    else:
        mesh = pliant.default_bar()
    body = pliant.ElasticBody(mesh)
    lo, hi = mesh.bbox_min[0], mesh.bbox_max[0]
    # each end is held over its last 2 cm, as the grippers will hold it
    ends = body.nodes_where(lambda X: (X[:, 0] <= lo + 0.02 + 1e-9) | (X[:, 0] >= hi - 0.02 - 1e-9))
    body.anchor(ends)
    return body


def cmd_demo(args) -> int:
    body = _default_bar_body(args.mesh, args.cells_across)
    mesh = body.mesh
    t0 = time.perf_counter()
    s = body.solve()
    wall = time.perf_counter() - t0
    print("pliant demo: elastic bar under gravity, held at both ends by anchor springs")
    print(f"  mesh              {mesh.num_nodes} nodes, {mesh.num_tets} tetrahedra")
    print(f"  material          E = {body.material.youngs_modulus:g} Pa, nu = {body.material.poisson_ratio:g}, "
          f"rho = {body.material.density:g} kg/m^3, weight {body.weight * 1e3:.3f} mN")
    print(f"  anchors           {sum(len(a.nodes) for a in body.anchors)} nodes, "
          f"K = {body.anchors[0].stiffness:.4g} N/m")
    print(f"  status            {s.status.name}")
    print(f"  Newton iterations {s.iterations}")
    print(f"  residual          {s.residual:.3e} N (tolerance {s.tolerance:.3e} N)")
    print(f"  max sag           {body.max_sag() * 1e3:.3f} mm")
    print(f"  time              {wall * 1e3:.2f} ms")
    if s.message:
        print(f"  message           {s.message}")
    if args.export:
        body.export(args.export)
        print(f"  exported          {args.export}")
    return EXIT_OK if s.converged else EXIT_FAILED


def cmd_bench(args) -> int:
    from . import bench

    return bench.main(args)


def cmd_stream(args) -> int:
    from .stream import commands

    return commands.main(args)


def cmd_mesh(args) -> int:
    from . import meshgen

    return meshgen.main(args)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="pliant", description="Interactive robotic shaping of elastic objects.")
    p.add_argument("--version", action="version", version=f"pliant {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    d = sub.add_parser("demo", help="solve the default bar under gravity and print a summary",
                       description="Solve the default 320 mm foam bar under gravity, held at both ends "
                                   "by anchor springs, and print a summary.")
    d.add_argument("--export", metavar="PATH", help="write the solved state (.npz or .vtu by suffix)")
    d.add_argument("--mesh", metavar="PATH", help="use this bar mesh (.msh, .vtu, .mesh) instead")
    d.add_argument("--cells-across", type=int, metavar="N", help="generate a bar with N cells across")
    d.set_defaults(func=cmd_demo)

    b = sub.add_parser("bench", help="run the benchmarks and print the table",
                       description="Benchmarks; numbers go to stdout and, with --csv, to a CSV file.")
    from . import bench

    bench.add_arguments(b)
    b.set_defaults(func=cmd_bench)

    m = sub.add_parser("mesh", help="regenerate pliant's shipped meshes",
                       description="Regenerate the meshes in meshes/ with pliant's own generators.")
    from . import meshgen

    meshgen.add_arguments(m)
    m.set_defaults(func=cmd_mesh)

    st = sub.add_parser("stream", help="stream joint targets to the YuMi over EGM (run, sim)",
                        description="Stream joint targets to the YuMi over ABB EGM (run), or simulate the "
                                    "controller side (sim).")
    from .stream import commands as stream_commands

    stream_commands.add_arguments(st)
    st.set_defaults(func=cmd_stream)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    export = getattr(args, "export", None)
    if export and Path(export).suffix.lower() not in (".npz", ".vtu"):
        parser.exit(EXIT_USAGE, f"pliant: error: --export needs a .npz or .vtu path, got {export!r}\n")
    try:
        return args.func(args)
    except UsageError as err:
        parser.exit(EXIT_USAGE, f"pliant: error: {err}\n")
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as err:
        parser.exit(EXIT_USAGE, f"pliant: error: {err}\n")
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
