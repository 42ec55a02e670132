"""Which arm an argument names, and arguments given per arm (a value for both arms or 14)."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from .._core.stream import Arm


def as_arm(arm) -> Arm:
    """An Arm from an Arm, "left"/"right" (also "l", "rob_l", ...) or 0/1."""
    if isinstance(arm, Arm):
        return arm
    if isinstance(arm, str) and arm.lower() in ("left", "l", "rob_l"):
        return Arm.LEFT
    if isinstance(arm, str) and arm.lower() in ("right", "r", "rob_r"):
        return Arm.RIGHT
    if arm in (0, 1):
        return Arm(arm)
    raise ValueError(f"arm must be 'left' or 'right', got {arm!r}")


def as_arms(arms: Iterable) -> tuple[Arm, ...]:
    """The distinct arms named, in order; at least one."""
    out = tuple(dict.fromkeys(as_arm(a) for a in arms))
    if not out:
        raise ValueError("enable at least one arm")
    return out


def per_arm_values(value, name: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    """None, a scalar, (7,) for both arms, or (14,) -> a (7,) array per arm (or None)."""
    if value is None:
        return None, None
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(7, float(a))
    if a.shape == (7,):
        return a, a
    if a.shape == (14,):
        return a[:7], a[7:]
    raise ValueError(f"{name} must be a number, 7 values (both arms) or 14 values, got shape {a.shape}")


def two_ports(value, name: str) -> tuple[int, int]:
    """(left, right) port numbers, each in 0..65535."""
    ports = tuple(int(p) for p in value)
    if len(ports) != 2 or any(not 0 <= p <= 65535 for p in ports):
        raise ValueError(f"{name} must be two port numbers (left, right) in 0..65535, got {value!r}")
    return ports

