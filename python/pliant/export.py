"""Export of solved states for outside tools.

``.npz`` keys (all SI units; outside tools rely on them, later versions only add keys):

=====================  ==========  ==================================================
key                    shape       meaning
=====================  ==========  ==================================================
``format_version``     ()          1
``rest_positions``     (n, 3)      rest node positions X (m)
``positions``          (n, 3)      solved node positions x (m)
``tets``               (m, 4)      node indices, positively oriented at rest
``youngs_modulus``     ()          E (Pa)
``poisson_ratio``      ()          nu
``density``            ()          rho (kg/m^3); nodal masses are rho V/4 per tet corner
``gravity``            (3,)        gravitational acceleration (m/s^2)
``anchor_nodes``       (k,)        anchored node indices (int64; may repeat)
``anchor_targets``     (k, 3)      spring target points (m)
``anchor_stiffness``   () or (k,)  K (N/m): a scalar when all springs share it
``fixed_nodes``        (f,)        nodes held exactly (Dirichlet), often empty
``status``             ()          solver status name, e.g. "CONVERGED"
``residual``           ()          largest nodal force of the free nodes at x (N)
=====================  ==========  ==================================================

The energy is E = sum_e V_e Psi(F_e) - sum_i m_i g . x_i + sum_k K/2 |x_{a_k} - t_k|^2 with the
compressible neo-Hookean Psi of DESIGN.md, mu = E/(2(1+nu)), lambda = E nu/((1+nu)(1-2nu)).
``.vtu`` files carry the solved positions as points, with point data ``displacement``,
``force`` and ``anchored`` and cell data ``volume_ratio`` (J), for ParaView.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from . import io as _io

__all__ = ["export_state", "load_state", "NPZ_FORMAT_VERSION"]

NPZ_FORMAT_VERSION = 1


def _anchor_arrays(body):
    nodes = [np.asarray(a.nodes, dtype=np.int64) for a in body.anchors]
    targets = [np.asarray(a.targets, dtype=np.float64) for a in body.anchors]
    stiff = [np.full(len(n), a.stiffness) for n, a in zip(nodes, body.anchors)]
    if not nodes:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.float64(0.0)
    k = np.concatenate(stiff)
    stiffness = np.float64(k[0]) if np.all(k == k[0]) else k
    return np.concatenate(nodes), np.concatenate(targets).reshape(-1, 3), stiffness


def export_state(path: str | PathLike, body, **extra) -> None:
    """Write ``body`` (an :class:`~pliant.statics.ElasticBody` or anything with the same
    attributes) to ``path``; the suffix picks ``.npz`` or ``.vtu``. ``extra`` arrays are added
    as further npz keys / vtu point data."""
    path = Path(path)
    suffix = path.suffix.lower()
    x = np.asarray(body.positions)
    nodes, targets, stiffness = _anchor_arrays(body)
    summary = body.last_summary
    if suffix == ".npz":
        np.savez(
            path,
            format_version=np.int64(NPZ_FORMAT_VERSION),
            rest_positions=body.mesh.rest_positions,
            positions=x,
            tets=body.mesh.tets,
            youngs_modulus=np.float64(body.material.youngs_modulus),
            poisson_ratio=np.float64(body.material.poisson_ratio),
            density=np.float64(body.material.density),
            gravity=np.asarray(body.gravity, dtype=np.float64),
            anchor_nodes=nodes,
            anchor_targets=targets,
            anchor_stiffness=stiffness,
            fixed_nodes=np.asarray(body.solver.fixed_nodes, dtype=np.int64),
            status=np.str_(summary.status.name if summary is not None else "NOT_SOLVED"),
            residual=np.float64(summary.residual if summary is not None else np.nan),
            **{k: np.asarray(v) for k, v in extra.items()},
        )
    elif suffix == ".vtu":
        anchored = np.zeros(body.mesh.num_nodes, dtype=np.float64)
        anchored[nodes] = 1.0
        point_data = {
            "displacement": x - body.mesh.rest_positions,
            "force": body.forces(),
            "anchored": anchored,
        }
        point_data.update({k: np.asarray(v) for k, v in extra.items()})
        cell_data = {"volume_ratio": body.elastic.volume_ratios(x)}
        _io.write_vtu(path, x, body.mesh.tets, point_data=point_data, cell_data=cell_data)
    else:
        raise ValueError(f"export: unknown suffix {path.suffix!r} for {path} (use .npz or .vtu)")


def load_state(path: str | PathLike) -> dict:
    """Read an exported ``.npz`` back into a dict of numpy arrays (scalars as 0-d arrays)."""
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
