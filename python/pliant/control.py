"""Shape control: objectives over the equilibrium x(theta) and optimizers over the joint angles.

A :class:`~pliant.scenes.Scene` gives x(theta) and its sensitivity; objective terms measure how
far the object is from what the user wants (node targets, a centre-line) plus soft barriers for
joint limits and self-collision; :func:`minimize` finds the joint angles. Units: m, rad, s.
"""

from __future__ import annotations

import numpy as np

from ._core import control as _ctl

ShapeScene = _ctl.ShapeScene
ObjectiveTerm = _ctl.ObjectiveTerm
NodeTargets = _ctl.NodeTargets
CenterlineTarget = _ctl.CenterlineTarget
JointLimitBarrier = _ctl.JointLimitBarrier
CollisionBarrier = _ctl.CollisionBarrier
Smoothness = _ctl.Smoothness
UserTerm = _ctl.UserTerm
Objective = _ctl.Objective
Barrier = _ctl.Barrier
OptimizerOptions = _ctl.OptimizerOptions
OptimizerMethod = _ctl.OptimizerMethod
OptimizerStatus = _ctl.OptimizerStatus
OptimizationResult = _ctl.OptimizationResult

METHODS = ("lbfgs", "bfgs", "gauss_newton", "ipopt")

__all__ = [
    "ShapeScene", "ObjectiveTerm", "NodeTargets", "CenterlineTarget", "JointLimitBarrier", "CollisionBarrier",
    "Smoothness", "UserTerm", "Objective", "Barrier", "OptimizerOptions", "OptimizerMethod", "OptimizerStatus",
    "OptimizationResult", "minimize", "make_options", "METHODS",
]


def make_options(method: str = "lbfgs", **options) -> OptimizerOptions:
    """OptimizerOptions for ``method`` (one of METHODS) with any field set by keyword, e.g.
    ``make_options("bfgs", max_iterations=50, error_tolerance=1e-4)``."""
    o = OptimizerOptions()
    o.method = _ctl.optimizer_method_from_string(method)
    for key, value in options.items():
        if not hasattr(o, key):
            raise ValueError(f"unknown optimizer option {key!r}; options: {', '.join(n for n in dir(o) if not n.startswith('_'))}")
        setattr(o, key, value)
    return o


def minimize(scene, objective: Objective, theta_start=None, method: str = "lbfgs", **options) -> OptimizationResult:
    """Minimise ``objective`` over the joint angles from ``theta_start`` (default: the scene's
    current configuration). ``scene`` is a :class:`pliant.scenes.Scene` or a ShapeScene."""
    core = getattr(scene, "core", scene)
    theta = np.asarray(core.theta if theta_start is None else theta_start, dtype=np.float64)
    if theta.shape != core.theta.shape or not np.all(np.isfinite(theta)):
        raise ValueError(f"theta_start must be {core.theta.size} finite joint angles (rad)")
    return _ctl.minimize(core, objective, theta, make_options(method, **options))
