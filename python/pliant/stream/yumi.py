"""YuMi IRB 14000 facts the EGM streamer needs: joint order on the wire, hard limits, home pose,
ports and the conversion between pliant's chain-order radians and EGM's degrees."""

from __future__ import annotations

import numpy as np

from .._core import stream as _core
from .._core.stream import Arm

#: ABB axis number of each chain position of an arm.
CHAIN_TO_ABB_AXIS: tuple[int, ...] = tuple(_core.CHAIN_TO_ABB_AXIS)
#: Chain index (0-based) of ABB axis 1..7 (index 0..6).
ABB_AXIS_TO_CHAIN: tuple[int, ...] = tuple(CHAIN_TO_ABB_AXIS.index(a) for a in range(1, 8))
#: UDP ports of the left (ROB_L) and right (ROB_R) channels.
DEFAULT_PORTS = (6511, 6512)
#: The YuMi's controller address on its service port.
DEFAULT_CONTROLLER = "192.168.125.1"


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


_lower7, _upper7, _vmax7, _amax7 = _core.yumi_limits()
#: Hard limits of both arms, (14,) rad, [left 1..7, right 1..7] in chain order (the bounds the
#: YuMi controller reports: axes 1, 7 +-168.5 deg, 2 -143.5/+43.5, 3 -123.5/+80, 4 +-290,
#: 5 -88/+138, 6 +-229).
YUMI_LOWER = _frozen(np.concatenate([_lower7, _lower7]))
YUMI_UPPER = _frozen(np.concatenate([_upper7, _upper7]))
#: Velocity limits, (14,) rad/s: 180 deg/s for ABB axes 1, 2, 7, 3 and 400 deg/s for 4, 5, 6.
YUMI_MAX_VELOCITY = _frozen(np.concatenate([_vmax7, _vmax7]))
#: Shortest time (s) in which pliant lets a joint reach its hardware velocity from rest.
YUMI_MIN_RAMP_TIME: float = float(_core.YUMI_MIN_RAMP_TIME)
#: Acceleration bound, (14,) rad/s^2: YUMI_MAX_VELOCITY / YUMI_MIN_RAMP_TIME. ABB publishes no
#: joint accelerations for the YuMi; this is pliant's ceiling for validating limits (a value
#: such as 1e9 is rejected), not a tuning (the default is 6 % of it).
YUMI_MAX_ACCELERATION = _frozen(np.concatenate([_amax7, _amax7]))
#: ABB's sync/home pose, (14,) rad: chain [0, -130, +-135, 30, 0, 40, 0] deg.
YUMI_HOME = _frozen(np.concatenate([_core.yumi_home_pose(Arm.LEFT), _core.yumi_home_pose(Arm.RIGHT)]))


def chain_to_egm(theta7) -> tuple[np.ndarray, float]:
    """One arm's chain-order radians (7,) -> (EGM ``joints`` (6,) deg, ``externalJoints[0]`` deg)."""
    return _core.chain_to_egm(np.asarray(theta7, dtype=np.float64))


def egm_to_chain(joints6, axis7: float) -> np.ndarray:
    """EGM ``joints`` (6,) deg and ``externalJoints[0]`` deg -> chain-order radians (7,)."""
    return _core.egm_to_chain(np.asarray(joints6, dtype=np.float64), float(axis7))

