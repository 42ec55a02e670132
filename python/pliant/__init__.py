"""pliant: interactive robotic shaping of elastic objects.

The compiled core (``pliant._core``) does FEM statics, sensitivities and robot kinematics; this
package re-exports it with a Pythonic layer. Units are SI throughout (m, N, Pa, kg, s, rad).
"""

from __future__ import annotations

import os as _os

# The core's element loops run on OpenMP threads (PLIANT_THREADS, default every core). Idle
# OpenMP threads spin by default, which on a machine whose cores are busy (the controller, the
# GUI, other users) took the CPU the other threads needed: 2x slower solves on a loaded 2-core
# machine. Sleeping instead costs microseconds per loop. libgomp reads this when it loads; a
# value the user set is kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from . import _core
from . import control, io, mesh, robots, scenes, statics, stream
from .export import export_state, load_state
from .mesh import (
    SurfaceMesh,
    TetMesh,
    default_bar,
    default_frame,
    load_mesh,
    load_surface_mesh,
    make_bar,
    make_box,
    make_square_frame,
    save_mesh,
)
from .statics import (
    ElasticBody,
    Material,
    PsdProjection,
    StaticsOptions,
    StaticsSolver,
    StaticsStatus,
    StaticsSummary,
)

__version__ = _core.__version__

__all__ = [
    "__version__",
    "io",
    "mesh",
    "statics",
    "robots",
    "control",
    "scenes",
    "stream",
    "TetMesh",
    "SurfaceMesh",
    "make_box",
    "make_bar",
    "make_square_frame",
    "load_mesh",
    "save_mesh",
    "load_surface_mesh",
    "default_bar",
    "default_frame",
    "ElasticBody",
    "Material",
    "StaticsOptions",
    "StaticsSolver",
    "StaticsStatus",
    "StaticsSummary",
    "PsdProjection",
    "export_state",
    "load_state",
]
