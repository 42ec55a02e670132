"""``pliant bench calibrate``: fitting model parameters to markers (keep the cases the same
across versions).

20 markers on the default bar (pliant.calibrate.surface_markers, seed 1) at the three
pliant.calibrate.example_poses, measured on a "real" bar with E = 42 kPa, nu = 0.36, rho = 46
kg/m^3 and the left grip 2 mm off in y and -1 mm in z, with and without 1 mm Gaussian noise
(seed 0). The fit starts from the scene's defaults (E 50 kPa, nu 0.3, rho 40, no offset).

- E,nu,rho,offset: the issue's case. Shapes depend on E and rho nearly only through rho / E,
  so the fit warns that they are not identifiable; the row shows what comes out anyway.
- E,nu,offset (rho known): rho set to its true value (the bar weighed), E, nu and the offset fitted.

Times are of calibrate() alone (the observations are made beforehand): medians of repeats,
wall and CPU.
"""

from __future__ import annotations

import statistics
import time
import warnings

import numpy as np

from . import calibrate as cal
from . import scenes

COLUMNS = [
    ("case", "case", "{}"),
    ("noise_mm", "noise mm", "{:g}"),
    ("wall_ms", "wall ms", "{:.0f}"),
    ("cpu_ms", "CPU ms", "{:.0f}"),
    ("iterations", "iters", "{}"),
    ("statics_solves", "solves", "{}"),
    ("E", "E Pa", "{:.0f}"),
    ("E_err_pct", "E err %", "{:+.3f}"),
    ("E_std_pct", "E std %", "{:.3g}"),
    ("nu", "nu", "{:.4f}"),
    ("nu_err", "nu err", "{:+.2e}"),
    ("rho", "rho", "{:.2f}"),
    ("rho_err_pct", "rho err %", "{:+.3f}"),
    ("offset_err_mm", "offset err mm", "{:.2e}"),
    ("rms_mm", "rms mm", "{:.3f}"),
    ("unidentifiable", "not identifiable", "{}"),
]

TRUTH = {"E": 42e3, "nu": 0.36, "rho": 46.0, "offset": np.array([0.0, 0.002, -0.001])}


def _truth(scene):
    t = cal.example_truth(scene)
    t.material.density = TRUTH["rho"]
    return t


def run(repeats: int = 5) -> list[dict]:
    bar = scenes.yumi_bar()
    markers, poses = cal.surface_markers(bar.mesh, 20, seed=1), cal.example_poses(bar)
    truth = _truth(bar)
    rows = []
    for noise in (0.0, 1e-3):
        obs = cal.synthetic_observations(bar, poses, markers, truth, noise=noise, seed=0)
        for case, fit, known_rho in (("E,nu,rho,offset", "E,nu,rho,grip_offset_left", False),
                                     ("E,nu,offset (rho known)", "E,nu,grip_offset_left", True)):
            scene = bar
            if known_rho:
                scene = scenes.yumi_bar()
                p = scene.core.parameters
                p.material.density = TRUTH["rho"]
                scene.set_parameters(p)
            wall, cpu = [], []
            for _ in range(repeats):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", cal.CalibrationWarning)
                    t0, c0 = time.perf_counter(), time.process_time()
                    r = cal.calibrate(scene, obs, fit=fit)
                    wall.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
            v = r.values
            rho = v.get("density", scene.core.parameters.material.density)
            offset = np.array([v[f"grip_offset_left_{a}"] for a in "xyz"])
            rows.append({
                "case": case, "noise_mm": noise * 1e3, "wall_ms": statistics.median(wall) * 1e3,
                "cpu_ms": statistics.median(cpu) * 1e3, "iterations": r.iterations, "statics_solves": r.statics_solves,
                "E": v["youngs_modulus"], "E_err_pct": 100 * (v["youngs_modulus"] / TRUTH["E"] - 1),
                "E_std_pct": 100 * r.std["youngs_modulus"] / v["youngs_modulus"],
                "nu": v["poisson_ratio"], "nu_err": v["poisson_ratio"] - TRUTH["nu"], "rho": rho,
                "rho_err_pct": 100 * (rho / TRUTH["rho"] - 1),
                "offset_err_mm": float(np.linalg.norm(offset - TRUTH["offset"]) * 1e3), "rms_mm": r.rms_mm,
                "unidentifiable": " ".join(r.unidentifiable) or "-",
            })
    return rows
