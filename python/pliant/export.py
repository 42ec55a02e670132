"""Export of solved states for outside tools.

``.npz`` keys (all SI units; outside tools rely on them, later versions only add keys):

=====================  ==========  ==================================================
key                    shape       meaning
=====================  ==========  ==================================================
``format_version``     ()          1
``rest_positions``     (n, 3)      rest node positions X (m)
``positions``          (n, 3)      solved node positions x (m)
``tets``               (m, 4)      node indices, positively oriented at rest
``youngs_modulus``     () or (R,)  E (Pa); (R,) per region for an object of R materials
``poisson_ratio``      () or (R,)  nu
``density``            () or (R,)  rho (kg/m^3); nodal masses are rho V/4 per tet corner
``element_regions``    (m,)        region of each tet (int64), only with R > 1
``region_names``       (R,)        the regions' names, only with R > 1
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

__all__ = ["export_state", "export_scene", "load_state", "NPZ_FORMAT_VERSION"]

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


def _statics_arrays(mesh, material, gravity, x, anchor_nodes, anchor_targets, anchor_stiffness, fixed_nodes,
                    status: str, residual: float) -> dict:
    """The documented statics keys of an .npz export; ``material`` is one Material or a list of
    one per region of the mesh."""
    materials = list(material) if isinstance(material, (list, tuple)) else [material]
    several = len(materials) > 1
    # a scalar per parameter for one material, one value per region for several
    values = {k: np.array([getattr(m, k) for m in materials]) if several else np.float64(getattr(materials[0], k))
              for k in ("youngs_modulus", "poisson_ratio", "density")}
    regions = dict(element_regions=np.asarray(mesh.element_regions, dtype=np.int64),
                   region_names=np.array(list(mesh.region_names))) if several else {}
    return values | regions | dict(
        format_version=np.int64(NPZ_FORMAT_VERSION),
        rest_positions=mesh.rest_positions,
        positions=np.asarray(x),
        tets=mesh.tets,
        gravity=np.asarray(gravity, dtype=np.float64),
        anchor_nodes=np.asarray(anchor_nodes, dtype=np.int64),
        anchor_targets=np.asarray(anchor_targets, dtype=np.float64).reshape(-1, 3),
        anchor_stiffness=anchor_stiffness,
        fixed_nodes=np.asarray(fixed_nodes, dtype=np.int64),
        status=np.str_(status),
        residual=np.float64(residual),
    )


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
        arrays = _statics_arrays(body.mesh, body.material, body.gravity, x, nodes, targets, stiffness,
                                 body.solver.fixed_nodes, summary.status.name if summary is not None else "NOT_SOLVED",
                                 summary.residual if summary is not None else np.nan)
        arrays.update({k: np.asarray(v) for k, v in extra.items()})
        with open(path, "wb") as f:  # a file object: savez would append ".npz" to "state.NPZ"
            np.savez(f, **arrays)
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
    import zipfile

    try:
        # an .npz is a zip; numpy takes anything else for a pickle and says so, which misleads
        if Path(path).is_file() and not zipfile.is_zipfile(path):
            with open(path, "rb") as f:
                is_npy = f.read(6) == b"\x93NUMPY"
            raise ValueError("holds a single array, not an exported state" if is_npy else
                             "not an .npz archive (a zip of arrays written by pliant's export)")
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("holds a single array, not an exported state")
        with data:
            return {k: data[k] for k in data.files}
    except (ValueError, OSError, EOFError) as err:
        if isinstance(err, FileNotFoundError):
            raise
        raise ValueError(f"load_state: {path} is not a pliant state (.npz): {err}") from None


def export_scene(path: str | PathLike, scene, objective=None, **extra) -> None:
    """Write a scene's current state. ``.npz`` carries the statics keys above, with the grips
    written as anchors (``anchor_nodes`` = gripped nodes, ``anchor_targets`` = the gripper-fixed
    points T_e(theta) l_i, ``anchor_stiffness`` = K), plus ``theta`` (nq,) rad, ``joint_names``,
    ``grip_names`` and, from the objective's NodeTargets terms, ``target_nodes`` (t,) and
    ``target_positions`` (t, 3); CenterlineTarget terms add ``centerline_targets`` (s, 3) and
    ``centerline_centers`` (s, 3). ``.vtu`` carries the solved mesh with displacement, force,
    gripped and targeted point data."""
    from . import control

    path = Path(path)
    core = scene.core
    x = core.positions
    forces = -core.problem.gradient(x)
    gripped = np.asarray(core.grip_nodes, dtype=np.int64)
    free = np.ones(scene.mesh.num_nodes, dtype=bool)
    free[core.solver.fixed_nodes] = False
    residual = float(np.max(np.linalg.norm(forces[free], axis=1)))
    t_nodes, t_pos, c_targets, c_centers = [], [], [], []
    for term in objective.terms if objective is not None else []:
        if isinstance(term, control.NodeTargets):
            t_nodes.append(np.asarray(term.nodes, dtype=np.int64))
            t_pos.append(np.asarray(term.targets).reshape(-1, 3))
        elif isinstance(term, control.CenterlineTarget) and term.has_curve:
            c_targets.append(np.asarray(term.station_targets))
            c_centers.append(term.centers(x))
    target_nodes = np.concatenate(t_nodes) if t_nodes else np.zeros(0, np.int64)
    target_positions = np.concatenate(t_pos) if t_pos else np.zeros((0, 3))
    suffix = path.suffix.lower()
    if suffix == ".npz":
        arrays = _statics_arrays(scene.mesh, scene.materials, scene.gravity, x, gripped, core.grip_targets,
                                 np.float64(core.grip_stiffness), core.solver.fixed_nodes,
                                 core.last_summary.status.name if core.solved else "NOT_SOLVED", residual)
        arrays.update(
            theta=np.asarray(core.theta),
            joint_names=np.array(scene.robot.joint_names),
            grip_names=np.array(core.grip_names()),
            target_nodes=target_nodes,
            target_positions=target_positions,
        )
        if c_targets:
            arrays["centerline_targets"] = np.concatenate(c_targets)
            arrays["centerline_centers"] = np.concatenate(c_centers)
        arrays.update({k: np.asarray(v) for k, v in extra.items()})
        with open(path, "wb") as f:  # a file object: savez would append ".npz" to "state.NPZ"
            np.savez(f, **arrays)
    elif suffix == ".vtu":
        flags = np.zeros(scene.mesh.num_nodes)
        flags[gripped] = 1.0
        targeted = np.zeros(scene.mesh.num_nodes)
        targeted[target_nodes] = 1.0
        point_data = {"displacement": x - scene.mesh.rest_positions, "force": forces, "gripped": flags,
                      "targeted": targeted}
        point_data.update({k: np.asarray(v) for k, v in extra.items()})
        _io.write_vtu(path, x, scene.mesh.tets, point_data=point_data, cell_data={"volume_ratio": core.volume_ratios()})
    else:
        raise ValueError(f"export: unknown suffix {path.suffix!r} for {path} (use .npz or .vtu)")
