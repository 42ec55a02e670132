"""The EGM streamer: the C++ socket threads that answer each controller message, configured and
read from Python."""

from __future__ import annotations

import atexit
import sys
import threading
import time
from typing import Callable, Iterable, Sequence

import numpy as np

from .._core import stream as _core
# one definition of the motion defaults, shared with the interactive controller's published path
from .._core.control import DEFAULT_RAMP_TIME, DEFAULT_VELOCITY_SCALE
from .._core.stream import Arm, ChannelSnapshot, ChannelState, MotionLimits, StateEvent
from .arms import as_arm, as_arms, per_arm_values, two_ports
from .yumi import DEFAULT_CONTROLLER, DEFAULT_PORTS


def _histogram(h) -> dict:
    return {"count": h.count, "p50": h.quantile(0.5), "p90": h.quantile(0.9), "p99": h.quantile(0.99),
            "max": h.max, "mean": h.mean}


_COUNTERS = ("datagrams", "replies", "sessions", "restarts", "foreign", "malformed", "unusable", "implausible",
             "duplicates", "reordered", "late", "jumped", "superseded", "refused", "lost", "send_errors", "steps",
             "stale_replies", "suspended_replies")


class EgmStreamer:
    """Streams pliant joint targets to both YuMi arms over EGM.

    Parameters (keyword only; SI units):
      controller_address: the only address accepted ("192.168.125.1", the YuMi service port).
      controller_ports: the only source ports accepted (left, right); 0 accepts any.
      ports: local UDP ports (left, right), default 6511/6512; 0 picks a free one (see ports).
      bind_address: local address, default "0.0.0.0" (every interface, which the real controller
        needs); use "127.0.0.1" with the simulator.
      arms: which arms to stream, default both.
      velocity_scale: fraction of the YuMi velocity limits allowed (default 0.3), and ramp_time
        the time (s) to reach it (sets the acceleration limit, default 0.5 s).
      max_velocity, max_acceleration, lower, upper: explicit limits (rad/s, rad/s^2, rad): a
        number, 7 values (both arms) or 14; override velocity_scale/ramp_time and the hard limits
        (which they must lie within).
      target_timeout: a target older than this (s) is stale: the arms stop smoothly and hold.
      session_timeout: silence (s) of the session's controller endpoint that ends a session.
      cycle_time: the controller's EGM cycle (s), 4 ms by default (EGMActJoint \\SampleRate): one
        cycle of motion per reply. The channels measure the controller's cycle and refuse to move
        (ERROR CYCLE_TIME_MISMATCH) when it differs by more than 25 %.
      send_speed_ref: also send the joint velocity as speedRef feed-forward.
      realtime_priority: SCHED_FIFO priority of the socket threads (needs CAP_SYS_NICE).
      on_state_change: called with each StateEvent from a Python helper thread (never the
        real-time threads); without it, read events with events().
    """

    def __init__(
        self,
        *,
        controller_address: str = DEFAULT_CONTROLLER,
        controller_ports: Sequence[int] = (0, 0),
        ports: Sequence[int] = DEFAULT_PORTS,
        bind_address: str = "0.0.0.0",
        arms: Iterable = ("left", "right"),
        velocity_scale: float = DEFAULT_VELOCITY_SCALE,
        ramp_time: float = DEFAULT_RAMP_TIME,
        max_velocity=None,
        max_acceleration=None,
        lower=None,
        upper=None,
        target_timeout: float = 0.5,
        session_timeout: float = 0.5,
        cycle_time: float = 0.004,
        send_speed_ref: bool = False,
        realtime_priority: int = 0,
        on_state_change: Callable[[StateEvent], None] | None = None,
    ) -> None:
        enabled = as_arms(arms)
        ports = two_ports(ports, "ports")
        controller_ports = two_ports(controller_ports, "controller_ports")
        per_arm = {name: per_arm_values(v, name) for name, v in
                   (("max_velocity", max_velocity), ("max_acceleration", max_acceleration),
                    ("lower", lower), ("upper", upper))}
        cfg = _core.StreamerConfig()
        for arm in (Arm.LEFT, Arm.RIGHT):
            i = int(arm.value)
            c = _core.ChannelConfig.defaults(arm)
            c.bind_address = str(bind_address)
            c.port = ports[i]
            c.controller_address = str(controller_address)
            c.controller_port = controller_ports[i]
            limits = MotionLimits.yumi(float(velocity_scale), float(ramp_time))
            for name, values in per_arm.items():
                if values[i] is not None:
                    setattr(limits, name, values[i])
            limits.validate()
            c.limits = limits
            c.target_timeout = float(target_timeout)
            c.session_timeout = float(session_timeout)
            c.cycle_time = float(cycle_time)
            c.send_speed_ref = bool(send_speed_ref)
            c.realtime_priority = int(realtime_priority)
            c.validate()
            if arm == Arm.LEFT:
                cfg.left = c
            else:
                cfg.right = c
        cfg.enable_left = Arm.LEFT in enabled
        cfg.enable_right = Arm.RIGHT in enabled
        self._arms = enabled
        self._impl = _core.EgmStreamer(cfg)
        self._callback = on_state_change
        self._poller: threading.Thread | None = None
        self._poller_stop = threading.Event()

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> "EgmStreamer":
        """Bind the ports and start the socket threads (RuntimeError if a port is taken)."""
        self._impl.start()
        if self._callback is not None and self._poller is None:
            self._poller_stop.clear()
            self._poller = threading.Thread(target=self._deliver_events, name="pliant-egm-events", daemon=True)
            self._poller.start()
            # a streamer still running at exit: its event thread (which holds it) ends first, so
            # the streamer is freed and stopped like any other (else it would outlive the
            # interpreter, its C++ part never destroyed)
            atexit.register(self._stop_poller)
        return self

    def stop(self, timeout: float | None = None) -> bool:
        """Stop smoothly: drop the targets so both arms brake within their limits, wait until each
        arm's last reference is at rest (or its session has ended) or ``timeout`` seconds pass
        (default: ``default_stop_timeout``), then stop the socket threads; the controller then
        times out and ends EGM with the arms at rest. Returns True when every arm was at rest."""
        timeout = self._impl.default_stop_timeout if timeout is None else float(timeout)
        if not timeout >= 0:
            raise ValueError(f"timeout must be a non-negative number of seconds, got {timeout}")
        at_rest = self._impl.stop(timeout)
        self._stop_poller()
        return at_rest

    close = stop

    def abort(self) -> None:
        """Stop at once: the controller keeps the last reference it received, moving or not."""
        self._impl.abort()
        self._stop_poller()

    def _stop_poller(self) -> None:
        if self._poller is not None:
            atexit.unregister(self._stop_poller)
            self._poller_stop.set()
            self._poller.join()
            self._poller = None

    @property
    def default_stop_timeout(self) -> float:
        """Seconds stop() waits at most: twice the longest braking time from full speed, plus 1 s."""
        return self._impl.default_stop_timeout

    def __enter__(self) -> "EgmStreamer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # (a streamer dropped while running stops smoothly too: the C++ destructor calls stop())

    @property
    def running(self) -> bool:
        return self._impl.running

    @property
    def arms(self) -> tuple[Arm, ...]:
        return self._arms

    @property
    def ports(self) -> tuple[int | None, int | None]:
        """Bound UDP ports (left, right); None for a disabled arm, 0 before start()."""
        return tuple(self._impl.channel(a).port if self._impl.enabled(a) else None
                     for a in (Arm.LEFT, Arm.RIGHT))

    # -- targets --------------------------------------------------------------------------------
    def set_target(self, theta) -> int:
        """Set the target of both arms: 14 joint angles (rad), [left 1..7, right 1..7], chain order.

        Values outside the limits are clamped (the number clamped is returned); NaN or Inf raise
        ValueError and nothing is set. The socket threads move toward the latest target within
        the velocity and acceleration limits; a target not renewed within target_timeout goes
        stale and the arms stop smoothly.
        """
        theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(-1)
        if theta.shape != (14,):
            raise ValueError(f"theta must have 14 values [left 1..7, right 1..7] in radians, got {theta.size}")
        return self._impl.set_target(theta)

    def set_arm_target(self, arm, theta7) -> int:
        """Set one arm's target: 7 joint angles (rad, chain order)."""
        theta7 = np.ascontiguousarray(theta7, dtype=np.float64).reshape(-1)
        if theta7.shape != (7,):
            raise ValueError(f"theta must have 7 values (one arm, chain order), got {theta7.size}")
        return self._impl.set_arm_target(as_arm(arm), theta7)

    def hold(self) -> None:
        """Drop the targets: the arms decelerate within their limits and hold where they stop."""
        self._impl.clear_target()

    def follow(self, source: Callable[[], Sequence[float] | None], rate: float = 100.0,
               duration: float | None = None) -> int:
        """Call source() rate times a second and stream what it returns, until it returns None
        or duration seconds pass; then hold(). Returns the number of targets set.

        ``streamer.follow(lambda: controller.theta)`` is the whole hook-up for an optimizer that
        keeps its latest joint vector in ``controller.theta``. Exceptions from source propagate
        (after hold()).
        """
        if not rate > 0:
            raise ValueError(f"rate must be positive (Hz), got {rate}")
        period = 1.0 / rate
        count = 0
        t0 = time.monotonic()
        next_t = t0
        try:
            while duration is None or time.monotonic() - t0 < duration:
                theta = source()
                if theta is None:
                    break
                self.set_target(theta)
                count += 1
                next_t += period
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_t = time.monotonic()
        finally:
            self.hold()
        return count

    # -- state ----------------------------------------------------------------------------------
    def _snapshots(self) -> dict[Arm, ChannelSnapshot]:
        return {a: self._impl.channel(a).snapshot() for a in self._arms}

    def snapshot(self, arm) -> ChannelSnapshot:
        """The latest ChannelSnapshot of one arm."""
        return self._impl.channel(as_arm(arm)).snapshot()

    def _joined(self, field: str, valid: Callable[[ChannelSnapshot], bool]) -> np.ndarray:
        out = np.full(14, np.nan)
        for a, s in self._snapshots().items():
            if valid(s):
                out[7 * int(a.value): 7 * int(a.value) + 7] = getattr(s, field)
        return out

    @property
    def measured(self) -> np.ndarray:
        """(14,) rad, the controller's feedback joints, chain order; NaN for an arm not heard yet."""
        return self._joined("measured", lambda s: s.has_measured)

    @property
    def commanded(self) -> np.ndarray:
        """(14,) rad, the last reference sent to each arm; NaN before the first one."""
        return self._joined("commanded", lambda s: s.counters.replies > 0)

    @property
    def target(self) -> np.ndarray:
        """(14,) rad, the clamped target each arm's socket thread used for its last reply (so a
        new target shows up one controller cycle after set_target); NaN where none is set."""
        return self._joined("target", lambda s: s.has_target)

    @property
    def state(self) -> dict[str, ChannelState]:
        """{"left": ChannelState, "right": ChannelState} of the enabled arms."""
        return {a.name.lower(): s.state for a, s in self._snapshots().items()}

    def in_session(self) -> bool:
        """True when every enabled arm has a live EGM session."""
        return all(s.in_session for s in self._snapshots().values())

    def wait_for_session(self, timeout: float = 10.0) -> bool:
        """Wait until every enabled arm has a session (the controller runs EGMRunJoint)."""
        return self.wait_until(self.in_session, timeout)

    def wait_for_state(self, state: ChannelState, timeout: float = 10.0) -> bool:
        """Wait until every enabled arm is in state."""
        return self.wait_until(lambda: all(s == state for s in self.state.values()), timeout)

    @staticmethod
    def wait_until(predicate: Callable[[], bool], timeout: float, poll: float = 0.005) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll)

    def events(self, timeout: float = 0.0) -> list[StateEvent]:
        """State changes since the last call (both arms, oldest first); waits up to timeout s for
        at least one. Empty when on_state_change consumes them."""
        deadline = time.monotonic() + timeout
        while True:
            ev = [e for a in self._arms for e in self._impl.channel(a).poll_events()]
            if ev or time.monotonic() >= deadline or self._callback is not None:
                return sorted(ev, key=lambda e: e.time)
            time.sleep(0.005)

    def _deliver_events(self) -> None:
        def deliver():
            for e in sorted((e for a in self._arms for e in self._impl.channel(a).poll_events()),
                            key=lambda e: e.time):
                try:
                    self._callback(e)
                except Exception:  # a faulty callback must not stop event delivery
                    sys.excepthook(*sys.exc_info())

        while not self._poller_stop.is_set():
            deliver()
            self._poller_stop.wait(0.01)
        deliver()  # what stop() queued

    def describe(self) -> dict[str, str]:
        """{"left": text, "right": text}: what each enabled arm's state means and, for an
        ERROR, SUSPENDED or WAITING state, what to check (endpoints, measured cycle, settings)."""
        return {a.name.lower(): self._impl.channel(a).describe_state() for a in self._arms}

    def inject_stall(self, seconds: float, arm=None) -> None:
        """Fault injection for tests and benchmarks: the socket thread of one arm (or both) sleeps
        once for ``seconds``, as when the host stalls the streaming process."""
        for a in (self._arms if arm is None else (as_arm(arm),)):
            self._impl.channel(a).inject_stall(float(seconds))

    def statistics(self) -> dict[str, dict]:
        """Per arm: state and reason, counters (packets in/out, drops by reason; every datagram
        counted once), reply latency and processing time quantiles (s), cycle interval
        mean/std (jitter)/max (s), the controller's measured cycle (s), the largest
        velocity/acceleration sent (rad/s, rad/s^2), CPU seconds of the socket thread."""
        out = {}
        for a in self._arms:
            ch = self._impl.channel(a)
            s = ch.snapshot()
            d = {"state": s.state, "reason": s.reason, "in_session": s.in_session,
                 "session_source": s.session_source, "message": ch.describe_state(),
                 "measured_cycle_time": s.measured_cycle_time, "cycle_time_checked": s.cycle_time_checked}
            d.update({k: getattr(s.counters, k) for k in _COUNTERS})
            d["latency"] = _histogram(ch.latency)
            d["processing"] = _histogram(ch.processing)
            iv = ch.intervals
            d["interval"] = {"mean": s.interval_mean, "std": s.interval_std, "max": s.interval_max,
                             "p99": iv.quantile(0.99), "count": iv.count}
            d["max_velocity"] = s.max_velocity
            d["max_acceleration"] = s.max_acceleration
            d["targets_clamped"] = ch.targets_clamped
            d["events_dropped"] = ch.events_dropped
            d["cpu_seconds"] = s.cpu_seconds
            d["realtime"] = s.realtime
            d["utilization_rate"] = s.utilization_rate
            out[a.name.lower()] = d
        return out

    def limits(self, arm) -> MotionLimits:
        """The limits enforced on one arm."""
        return self._impl.channel(as_arm(arm)).config.limits

    def __repr__(self) -> str:
        states = ", ".join(f"{k}={v.name}" for k, v in self.state.items())
        return f"EgmStreamer(ports={self.ports}, {states}, running={self.running})"

