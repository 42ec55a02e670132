"""Streaming joint targets to the YuMi IRB 14000 over ABB EGM (Externally Guided Motion).

One UDP channel per arm (``ROB_L`` on port 6511, ``ROB_R`` on port 6512 by default). The
controller sends an ``EgmRobot`` every 4 ms; a C++ socket thread per arm answers each one at once
with an ``EgmSensor`` joint reference. Python only sets targets and reads state: it never runs on
those threads, and nothing it sends, and nothing the network or the controller does, can break
the safety rules enforced in C++:

- hard joint limits; per-joint velocity and acceleration limits; no NaN on the wire;
- each reply moves at most one controller cycle's allowed motion from the previous reply,
  whatever was lost, late or piled up (a gap slows the trajectory down, it never catches up);
- the measured position is the first reply of every session; nothing moves until the
  controller's measured cycle matches ``cycle_time``;
- a session is bound to the controller address and port that started it; late, reordered and
  duplicated datagrams are dropped, and a controller restart needs several consecutive messages of
  the new sequence; a second stream on the port or a storm of restarts is an ERROR (brake, hold);
- feedback outside the joint limits, non-finite or faster than the arm can move is dropped;
- while the controller reports motors off, MCI (EGM) not running or RAPID stopped, the replies
  hold the measured position (state SUSPENDED); motion resumes as a new session from there;
- a target older than ``target_timeout`` stops the arms smoothly, and leaving
  ``with EgmStreamer(...)`` (or ``stop()``) brakes them to rest before the sockets close.

Joint vectors are pliant's: 14 values in radians, ``[left 1..7, right 1..7]``, each arm in
kinematic chain order, where chain position 3 is ABB axis 7::

    chain position  1  2  3  4  5  6  7
    ABB axis        1  2  7  3  4  5  6

On the wire EGM carries ABB axes 1..6 in ``joints`` and axis 7 in ``externalJoints[0]``, in
degrees; the conversion happens in C++.

Hooking pliant's interactive controller up is one line (once the robot is where the scene is,
see :func:`pliant.control.start_mismatch`)::

    with pliant.stream.EgmStreamer(controller_address="192.168.125.1") as streamer:
        streamer.wait_for_session(timeout=30)
        streamer.follow(lambda: ctl.state.goal)     # or: streamer.set_target(theta) in a loop
    # leaving the block brakes both arms to rest, then closes the sockets

The streamer steps the same motion profile, with the same default limits, as the controller's
published path (``ctl.state.theta``), so following the controller's goal moves the arm along
that path.

Without hardware, :func:`loopback` wires a streamer to a :class:`SimulatedController` on
127.0.0.1.
"""

from __future__ import annotations

# this package is a facade: the C++ types and enums, and one module per job below
from .._core.stream import (Arm, ChannelConfig, ChannelSnapshot, ChannelState, MciState, MotionLimits, MotorState,
                            RapidExecState, SimFaults, StateEvent, StateReason, StrangerMode, is_latched,
                            mech_unit_name)
from .codec import decode_robot, decode_sensor, encode_sensor
from .simulator import SimulatedController
from .streamer import EgmStreamer
from .testbed import loopback
from .yumi import (ABB_AXIS_TO_CHAIN, CHAIN_TO_ABB_AXIS, DEFAULT_CONTROLLER, DEFAULT_PORTS, YUMI_HOME, YUMI_LOWER,
                   YUMI_MAX_ACCELERATION, YUMI_MAX_VELOCITY, YUMI_MIN_RAMP_TIME, YUMI_UPPER, chain_to_egm,
                   egm_to_chain)

__all__ = [
    "Arm",
    "ChannelConfig",
    "ChannelSnapshot",
    "ChannelState",
    "StateReason",
    "StateEvent",
    "MotionLimits",
    "MotorState",
    "MciState",
    "RapidExecState",
    "StrangerMode",
    "SimFaults",
    "is_latched",
    "mech_unit_name",
    "EgmStreamer",
    "SimulatedController",
    "loopback",
    "CHAIN_TO_ABB_AXIS",
    "ABB_AXIS_TO_CHAIN",
    "YUMI_LOWER",
    "YUMI_UPPER",
    "YUMI_MAX_VELOCITY",
    "YUMI_MAX_ACCELERATION",
    "YUMI_MIN_RAMP_TIME",
    "YUMI_HOME",
    "DEFAULT_PORTS",
    "DEFAULT_CONTROLLER",
    "chain_to_egm",
    "egm_to_chain",
    "encode_sensor",
    "decode_sensor",
    "decode_robot",
]
