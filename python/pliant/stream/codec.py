"""The EGM wire format: EgmSensor replies encoded, EgmRobot and EgmSensor messages decoded (in C++,
byte for byte what protobuf writes)."""

from __future__ import annotations

import numpy as np

from .._core import stream as _core

decode_sensor = _core.decode_sensor
decode_robot = _core.decode_robot


def encode_sensor(seqno: int, tm: int, joints, external_joints, speed_joints=None,
                  speed_external_joints=None) -> bytes:
    """Serialize an EgmSensor joint reference exactly as protobuf would: header (seqno, tm in ms,
    MSGTYPE_CORRECTION), planned joints and externalJoints (degrees), optional speedRef (deg/s)."""
    def arr(v):
        return None if v is None else np.ascontiguousarray(v, dtype=np.float64).reshape(-1)

    return _core.encode_sensor(int(seqno), int(tm), arr(joints), arr(external_joints), arr(speed_joints),
                               arr(speed_external_joints))

