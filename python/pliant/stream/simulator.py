"""The controller side of EGM, simulated in C++ for tests, benchmarks and `pliant stream sim`."""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from .._core import stream as _core
from .._core.stream import Arm, MciState, MotionLimits, MotorState, RapidExecState, SimFaults, StrangerMode
from .arms import as_arm, as_arms, two_ports
from .yumi import DEFAULT_PORTS, YUMI_HOME

_FAULTS = ("loss", "reply_loss", "delay_probability", "delay", "late", "late_delay", "duplicate", "reorder",
           "garbage", "bad_feedback")
_STRANGER_MODES = {"off": StrangerMode.OFF, "seqno_zero": StrangerMode.SEQNO_ZERO,
                   "next_seqno": StrangerMode.NEXT_SEQNO, "ahead": StrangerMode.AHEAD}
_SIM_COUNTERS = ("ticks", "sent", "dropped", "delayed", "duplicated", "reordered", "received", "reply_dropped",
                 "consumed", "missed_cycles", "catch_up_cycles", "comm_timeouts", "foreign", "malformed", "bad_references", "limit_violations",
                 "queue_overflow", "max_queue_depth", "restarts", "flushed", "sensor_sessions", "garbage_sent",
                 "late_sent", "bad_feedback_sent", "silenced", "egm_running", "egm_starts", "max_step_ratio",
                 "step_violations", "stranger_sent", "stranger_replies")


class SimulatedController:
    """The controller side of EGM for both YuMi arms, at 250 Hz, in C++.

    Each cycle and arm it consumes the next queued reference (none = a missed cycle), moves its
    joints toward it with a first-order lag (time_constant s) within ABB's limits, and sends an
    EgmRobot (feedback, planned, motor/MCI/RAPID states) to sensor_address:sensor_ports. After
    comm_timeout s without references it gives up on the sensor (counted in comm_timeouts).
    Faults (probabilities per message): loss, reply_loss, delay_probability (with delay s;
    later messages queue behind), late (with late_delay s; later messages overtake it),
    duplicate, reorder, garbage, bad_feedback (impossible joint values). Situations: restart()
    sets the seqno back to 0, silence() stops the messages for a while (seqno counting on),
    set_execution_state() reports motors off / MCI or RAPID stopped (the arm then holds),
    set_stranger() adds a sender on the controller's address with its own port. Each received
    reference is judged against reference_limits: max_step_ratio is its largest step over one
    cycle's allowed motion (<= 1 is safe).

    Sockets bind at construction (bind_address, ports; 0 = free ports), so ports is known before
    start().
    """

    def __init__(self, sensor_ports: Sequence[int] = DEFAULT_PORTS, *, sensor_address: str = "127.0.0.1",
                 bind_address: str = "127.0.0.1", ports: Sequence[int] = (0, 0),
                 arms: Iterable = ("left", "right"), cycle_time: float = 0.004, time_constant: float = 0.02,
                 comm_timeout: float = 1.0, initial=None, seed: int = 1, realtime_priority: int = 0,
                 reference_limits: MotionLimits | None = None, **faults) -> None:
        enabled = as_arms(arms)
        sensor_ports = two_ports(sensor_ports, "sensor_ports")
        ports = two_ports(ports, "ports")
        cfg = _core.SimConfig.defaults()
        cfg.bind_address = str(bind_address)
        cfg.sensor_address = str(sensor_address)
        cfg.enable_left = Arm.LEFT in enabled
        cfg.enable_right = Arm.RIGHT in enabled
        cfg.cycle_time = float(cycle_time)
        cfg.time_constant = float(time_constant)
        cfg.comm_timeout = float(comm_timeout)
        cfg.seed = int(seed)
        cfg.realtime_priority = int(realtime_priority)
        cfg.faults = self._faults(faults)
        init = np.asarray(YUMI_HOME if initial is None else initial, dtype=np.float64).reshape(-1)
        if init.shape != (14,):
            raise ValueError(f"initial must have 14 joint angles (rad), got {init.size}")
        for arm, sub in ((Arm.LEFT, cfg.left), (Arm.RIGHT, cfg.right)):
            i = int(arm.value)
            sub.port = ports[i]
            sub.sensor_port = sensor_ports[i]
            sub.initial = init[7 * i: 7 * i + 7]
            if reference_limits is not None:
                sub.reference_limits = reference_limits
        cfg.validate()
        self._arms = enabled
        self._impl = _core.SimulatedController(cfg)

    @staticmethod
    def _faults(kw: dict) -> SimFaults:
        f = SimFaults()
        for k, v in kw.items():
            if not hasattr(f, k):
                raise ValueError(f"unknown fault {k!r}; known: {', '.join(_FAULTS)}")
            setattr(f, k, float(v))
        f.validate()
        return f

    @property
    def ports(self) -> tuple[int, int]:
        """The simulated controller's own ports (left, right): the streamer's controller_ports."""
        return tuple(self._impl.port(a) if a in self._arms else 0 for a in (Arm.LEFT, Arm.RIGHT))

    def connect(self, sensor_ports: Sequence[int | None]) -> None:
        """Send to these streamer ports (left, right); before start()."""
        for arm, p in zip((Arm.LEFT, Arm.RIGHT), sensor_ports):
            if p is not None and arm in self._arms:
                self._impl.set_sensor_port(arm, int(p))

    def start(self) -> "SimulatedController":
        self._impl.start()
        return self

    def stop(self) -> None:
        self._impl.stop()

    def __enter__(self) -> "SimulatedController":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._impl.running

    def set_faults(self, **faults) -> None:
        """Replace the injected faults (unnamed ones become 0; delay defaults to 0.02 s)."""
        self._impl.set_faults(self._faults(faults))

    def _which(self, arm) -> tuple[Arm, ...]:
        return self._arms if arm is None else (as_arm(arm),)

    def restart(self, arm=None, pause: float = 0.0) -> None:
        """Restart one arm's controller (or both): silent for pause s, then seqno 0."""
        for a in self._which(arm):
            self._impl.restart(a, float(pause))

    def silence(self, duration: float, arm=None) -> None:
        """No EgmRobot from one arm (or both) for duration s; the seqno keeps counting."""
        for a in self._which(arm):
            self._impl.silence(a, float(duration))

    def set_execution_state(self, arm=None, motors: MotorState = MotorState.MOTORS_ON,
                            mci: MciState = MciState.MCI_RUNNING,
                            rapid: RapidExecState = RapidExecState.RAPID_RUNNING) -> None:
        """The states one arm (or both) reports; unless motors are on, MCI runs and RAPID is not
        stopped, the arm ignores references and holds (and starts from where it is later)."""
        for a in self._which(arm):
            self._impl.set_execution_state(a, MotorState(motors), MciState(mci), RapidExecState(rapid))

    def set_stranger(self, arm, mode, rate: float = 10.0) -> None:
        """A stranger on the controller's address (its own port) sending EgmRobots to one arm's
        streamer port rate times a second: mode "seqno_zero", "next_seqno", "ahead" (+100) or
        "off" (or a StrangerMode)."""
        if isinstance(mode, str):
            if mode not in _STRANGER_MODES:
                raise ValueError(f"stranger mode must be one of {', '.join(_STRANGER_MODES)}, got {mode!r}")
            mode = _STRANGER_MODES[mode]
        self._impl.set_stranger(as_arm(arm), StrangerMode(mode), float(rate))

    def set_reference_limits(self, arm, limits: MotionLimits) -> None:
        """The limits one arm's received references are judged against (before start())."""
        self._impl.set_reference_limits(as_arm(arm), limits)

    def status(self):
        return self._impl.status()

    def _joined(self, field: str) -> np.ndarray:
        st = self._impl.status()
        out = np.full(14, np.nan)
        for a, s in ((Arm.LEFT, st.left), (Arm.RIGHT, st.right)):
            if s.enabled:
                out[7 * int(a.value): 7 * int(a.value) + 7] = getattr(s, field)
        return out

    @property
    def joints(self) -> np.ndarray:
        """(14,) rad, the simulated measured joints (chain order)."""
        return self._joined("joints")

    @property
    def references(self) -> np.ndarray:
        """(14,) rad, the references the simulated controller is following."""
        return self._joined("reference")

    def statistics(self) -> dict:
        """Per arm counters, the largest velocity/acceleration the received references imply,
        and the simulator's own timing (late ticks, CPU seconds)."""
        st = self._impl.status()
        out = {"ticks": st.ticks, "late_ticks": st.late_ticks, "max_lateness": st.max_lateness,
               "cpu_seconds": st.cpu_seconds, "realtime": st.realtime}
        for a, s in ((Arm.LEFT, st.left), (Arm.RIGHT, st.right)):
            if s.enabled:
                d = {k: getattr(s, k) for k in _SIM_COUNTERS}
                d["max_velocity"] = s.max_velocity
                d["max_acceleration"] = s.max_acceleration
                d["reference_min"] = s.reference_min
                d["reference_max"] = s.reference_max
                out[a.name.lower()] = d
        return out

