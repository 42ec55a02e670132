"""``pliant bench stream``: EGM streaming on loopback against the simulated controller.

Nominal run: both arms at 250 Hz for --duration seconds (default 60), the streamer following a
slow sine target set from Python at 100 Hz (so the trajectory generator works every cycle).
Reported per arm: controller cycles, replies, missed cycles (cycles in which the simulated
controller found no new reference although the streamer had at least half a cycle to send one:
the number that matters on the robot), catch-up cycles (the simulator itself was stalled and ran
cycles back to back, which no real controller does), reply latency (kernel receive of the
EgmRobot to the EgmSensor leaving sendto) median / p99 / max, the user-space part of it, cycle
interval jitter, and CPU use of the socket thread; plus the simulator's own late cycles and the
whole process's CPU. Targets: p99 latency under 0.5 ms and zero missed cycles.

``--faults``: one row per situation the streamer must survive (issue 10), each on a fresh
loopback with both arms following a fast sine (at their velocity and acceleration limits most
of the time): the fault is injected while the arms move, the run goes on, and the streamer is
stopped smoothly while moving. Per row: the largest step of a reference from the previous one
over one cycle's allowed motion as the simulated controller judged it (must be <= 1), hard
limit violations (0), restarts the streamer saw that the controller did not make (0), replies
to strangers or to a misrouted arm (0), the time to a smooth stop (wall and CPU) and the speed
it stopped from, each arm's state before the stop, p99 reply latency and missed cycles, and the
run's wall and CPU time. Two nominal rows, with and without SCHED_FIFO, come first.
"""

from __future__ import annotations

import csv
import math
import resource
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

COLUMNS = [
    ("arm", "arm", "{}"),
    ("cycles", "cycles", "{}"),
    ("replies", "replies", "{}"),
    ("missed", "missed cycles", "{}"),
    ("catch_up", "sim catch-up cycles", "{}"),
    ("lat_p50_us", "latency p50 us", "{:.1f}"),
    ("lat_p99_us", "latency p99 us", "{:.1f}"),
    ("lat_max_us", "latency max us", "{:.1f}"),
    ("proc_p50_us", "processing p50 us", "{:.1f}"),
    ("proc_p99_us", "processing p99 us", "{:.1f}"),
    ("jitter_us", "interval std us", "{:.1f}"),
    ("interval_max_ms", "interval max ms", "{:.2f}"),
    ("cpu_percent", "thread CPU %", "{:.2f}"),
]

P99_TARGET = 0.5e-3  # s


def run(duration: float = 60.0, progress: bool = True, realtime_priority: int = 0) -> tuple[list[dict], dict]:
    from .testbed import loopback
    from .yumi import YUMI_HOME

    amplitude, frequency = 0.2, 0.25  # rad, Hz: within the default limits, always moving
    sign = np.where(np.arange(14) % 2 == 0, 1.0, -1.0)
    usage0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.monotonic()
    rt = int(realtime_priority)
    with loopback(realtime_priority=rt, sim={"realtime_priority": rt}) as (streamer, sim):
        if not streamer.wait_for_session(10.0):
            raise RuntimeError("the simulated controller did not start a session")
        t0 = time.monotonic()
        last = t0

        def target():
            nonlocal last
            now = time.monotonic()
            if now - t0 >= duration:
                return None
            if progress and now - last >= 10.0:
                last = now
                print(f"  ... {now - t0:.0f} / {duration:.0f} s", flush=True)
            return YUMI_HOME + sign * amplitude * math.sin(2 * math.pi * frequency * (now - t0))

        streamer.follow(target, rate=100.0)
        elapsed = time.monotonic() - t0
    wall = time.monotonic() - wall0
    usage1 = resource.getrusage(resource.RUSAGE_SELF)
    stats = streamer.statistics()
    simstats = sim.statistics()
    rows = []
    for arm in ("left", "right"):
        s, c = stats[arm], simstats[arm]
        rows.append({
            "arm": {"left": "ROB_L", "right": "ROB_R"}[arm],
            "cycles": c["ticks"],
            "replies": s["replies"],
            "missed": c["missed_cycles"],
            "catch_up": c["catch_up_cycles"],
            "lat_p50_us": s["latency"]["p50"] * 1e6,
            "lat_p99_us": s["latency"]["p99"] * 1e6,
            "lat_max_us": s["latency"]["max"] * 1e6,
            "proc_p50_us": s["processing"]["p50"] * 1e6,
            "proc_p99_us": s["processing"]["p99"] * 1e6,
            "jitter_us": s["interval"]["std"] * 1e6,
            "interval_max_ms": s["interval"]["max"] * 1e3,
            "cpu_percent": 100.0 * s["cpu_seconds"] / wall,
            "limit_violations": c["limit_violations"],
            "lost": s["lost"],
        })
    cpu = (usage1.ru_utime + usage1.ru_stime) - (usage0.ru_utime + usage0.ru_stime)
    summary = {
        "duration": elapsed,
        "sim_late_cycles": simstats["late_ticks"],
        "sim_max_lateness_ms": simstats["max_lateness"] * 1e3,
        "sim_cpu_percent": 100.0 * simstats["cpu_seconds"] / wall,
        "process_cpu_percent": 100.0 * cpu / wall,
        "realtime": bool(stats["left"]["realtime"] and stats["right"]["realtime"] and simstats["realtime"]),
    }
    return rows, summary


def print_table(rows: list[dict], columns=COLUMNS) -> None:
    heads = [h for _, h, _ in columns]
    cells = [[fmt.format(r[k]) for k, _, fmt in columns] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    def line(values):  # the first column (a name) left-aligned, the numbers right-aligned
        return "  ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, w) in enumerate(zip(values, widths)))

    print(line(heads))
    for c in cells:
        print(line(c))


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


# ---------------------------------------------------------------------------------------------
# --faults

@dataclass
class Scenario:
    """One row of the fault table: a loopback configuration and what happens once the arms move."""

    name: str
    sim: dict = field(default_factory=dict)       # SimulatedController options (faults)
    streamer: dict = field(default_factory=dict)  # EgmStreamer options
    filter_ports: bool = True                     # False: any port of 127.0.0.1 may start a session
    route: Callable | None = None                 # streamer ports -> the ports the arms send to
    # (seconds after the arms move, action(streamer, sim)); the run goes on `settle` s after the last
    timeline: list = field(default_factory=list)
    settle: float = 1.0


def _storm(streamer, sim) -> None:
    sim.restart("left")


def _scenarios() -> list[Scenario]:
    from .._core.stream import MciState, RapidExecState

    def stop_rapid(streamer, sim):
        sim.set_execution_state("left", mci=MciState.MCI_STOPPED, rapid=RapidExecState.RAPID_STOPPED)

    def resume(streamer, sim):
        sim.set_execution_state("left")

    return [
        Scenario("20 % loss, both ways", sim={"loss": 0.2, "reply_loss": 0.2}, settle=2.0),
        Scenario("gap 450 ms (session timeout 0.5 s)", timeline=[(0.0, lambda st, sim: sim.silence(0.45, "left"))],
                 settle=1.5),
        Scenario("socket thread stalled 100 ms", timeline=[(0.0, lambda st, sim: st.inject_stall(0.1, "left"))]),
        Scenario("10 % of packets 40 ms late", sim={"late": 0.1, "late_delay": 0.04}, settle=2.0),
        Scenario("MCI/RAPID stopped 1 s", timeline=[(0.0, stop_rapid), (1.0, resume)], settle=1.5),
        Scenario("impossible feedback 5 %", sim={"bad_feedback": 0.05}, settle=2.0),
        Scenario("stranger, seqno 0 (10 Hz)", filter_ports=False,
                 timeline=[(0.0, lambda st, sim: sim.set_stranger("left", "seqno_zero", 10.0))], settle=2.0),
        Scenario("stranger, next seqno (10 Hz)", filter_ports=False,
                 timeline=[(0.0, lambda st, sim: sim.set_stranger("left", "next_seqno", 10.0))], settle=2.0),
        Scenario("stranger, seqno +100 (10 Hz)", filter_ports=False,
                 timeline=[(0.0, lambda st, sim: sim.set_stranger("left", "ahead", 10.0))], settle=2.0),
        # a stranger at the controller's own rate cannot be told from a second controller: ERROR
        Scenario("stranger, seqno 0 (250 Hz)", filter_ports=False,
                 timeline=[(0.0, lambda st, sim: sim.set_stranger("left", "seqno_zero", 250.0))], settle=1.0),
        Scenario("right arm on the left port", filter_ports=False, route=lambda p: (p[0], p[0]), settle=1.0),
        Scenario("cycle_time 0.04 s, controller 4 ms", streamer={"cycle_time": 0.04}, settle=1.0),
        Scenario("controller restart", timeline=[(0.0, lambda st, sim: sim.restart("left"))], settle=1.5),
        Scenario("restart storm (every 0.15 s)", timeline=[(0.15 * k, _storm) for k in range(8)], settle=0.5),
    ]


FAULT_COLUMNS = [
    ("fault", "fault", "{}"),
    ("step_ratio", "step/allowed", "{:.3f}"),
    ("violations", "limit viol.", "{}"),
    ("wrong_restarts", "wrong restarts", "{}"),
    ("stranger_replies", "replies to strangers", "{}"),
    ("stop", "smooth stop ms wall/CPU", "{}"),
    ("stop_speed", "stopped from", "{}"),  # the largest joint speed / its limit when stop() was called
    ("end", "state before stop (L / R)", "{}"),
    ("lat_p99_us", "p99 latency us", "{:.0f}"),
    ("missed", "missed cycles", "{}"),
    ("run", "run s wall/CPU", "{}"),
]

def _sine(amplitude: float, frequency: float):
    from .yumi import YUMI_HOME

    sign = np.where(np.arange(14) % 2 == 0, 1.0, -1.0)
    t0 = time.monotonic()
    return lambda: YUMI_HOME + sign * amplitude * math.sin(2 * math.pi * frequency * (time.monotonic() - t0))


def _end_state(streamer) -> str:
    def short(arm):
        s = streamer.snapshot(arm)
        state = s.state.name
        if state in ("ERROR", "SUSPENDED", "WAITING"):
            state += " " + s.reason.name
        return state
    return " / ".join(short(a) for a in streamer.arms)


def _drive(streamer, target, until: Callable[[], bool], seconds: float) -> None:
    """Set the target at 100 Hz for up to seconds, until until()."""
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        streamer.set_target(target())
        time.sleep(0.01)


def _moving(streamer, fraction: float = 0.5) -> bool:
    s = streamer.snapshot("left")
    return abs(s.commanded_velocity[0]) > fraction * streamer.limits("left").max_velocity[0]


def _errored(streamer) -> bool:
    from .._core.stream import ChannelState

    return any(s == ChannelState.ERROR for s in streamer.state.values())


def _largest_speed(streamer) -> float:
    """The largest joint speed over its limit, both arms: what a stop has to brake from."""
    return max(float(np.max(np.abs(streamer.snapshot(a).commanded_velocity) / streamer.limits(a).max_velocity))
               for a in streamer.arms)


def _row(name: str, streamer, sim, stop: tuple[float, float, bool], end: str, speed: float,
         start: tuple[float, float], misrouted: tuple[bool, bool] = (False, False)) -> dict:
    """A fault-table row from a stopped streamer and its (still running) simulator."""
    stop_wall, stop_cpu, at_rest = stop
    stats, simstats = streamer.statistics(), sim.statistics()
    arms = ("left", "right")
    return {
        "fault": name,
        "step_ratio": max(simstats[a]["max_step_ratio"] for a in arms),
        "violations": sum(simstats[a]["limit_violations"] for a in arms),
        "wrong_restarts": sum(max(0, stats[a]["restarts"] - simstats[a]["restarts"]) for a in arms),
        # the stranger's replies, and replies to an arm routed to the other arm's port
        "stranger_replies": sum(simstats[a]["stranger_replies"] for a in arms) +
        sum(simstats[a]["received"] for a, routed in zip(arms, misrouted) if routed),
        "stop": f"{stop_wall * 1e3:.0f}/{stop_cpu * 1e3:.0f}" + ("" if at_rest else " TIMEOUT"),
        "stop_speed": f"{speed * 100:.0f} % vmax",
        "end": end,
        "lat_p99_us": max(stats[a]["latency"]["p99"] for a in arms) * 1e6,
        "missed": sum(simstats[a]["missed_cycles"] for a in arms),
        "run": f"{time.monotonic() - start[0]:.1f}/{_cpu() - start[1]:.1f}",
        "at_rest": at_rest,
        "realtime": bool(stats["left"]["realtime"] and stats["right"]["realtime"] and simstats["realtime"]),
    }


def run_fault(sc: Scenario, quick: bool, realtime_priority: int = 0, nominal_duration: float | None = None) -> dict:
    """One row: a fresh loopback, the scenario's timeline while the arms move, a smooth stop."""
    from .testbed import loopback

    rt = int(realtime_priority)
    scale = 0.5 if quick else 1.0
    start = (time.monotonic(), _cpu())
    target = _sine(0.6, 0.4)  # fast enough to run at the velocity/acceleration limits
    sim_options = {"seed": 7, "realtime_priority": rt, **sc.sim}
    with loopback(sim=sim_options, filter_ports=sc.filter_ports, route=sc.route, realtime_priority=rt,
                  **sc.streamer) as (streamer, sim):
        def drive(until, seconds):
            _drive(streamer, target, until, seconds)

        drive(lambda: (streamer.in_session() and _moving(streamer)) or _errored(streamer), 5.0)
        if nominal_duration is not None:
            drive(lambda: False, nominal_duration)
        t_fault = time.monotonic()
        for offset, action in sorted(sc.timeline, key=lambda e: e[0]):
            drive(lambda: False, t_fault + offset * scale - time.monotonic() if offset else 0.0)
            action(streamer, sim)
        last = max((o for o, _ in sc.timeline), default=0.0) * scale
        drive(lambda: False, t_fault + last + sc.settle * scale - time.monotonic())
        # stop while moving (an arm held by an error or a suspension is stopped as it is)
        drive(lambda: _moving(streamer) or _errored(streamer), 3.0)
        end, speed = _end_state(streamer), _largest_speed(streamer)
        c0, w0 = _cpu(), time.monotonic()
        at_rest = streamer.stop()
        stop = (time.monotonic() - w0, _cpu() - c0, at_rest)
        routed = sc.route((1, 2)) if sc.route else (1, 2)
        return _row(sc.name, streamer, sim, stop, end, speed, start, (routed[0] != 1, routed[1] != 2))


def run_with_exit(quick: bool) -> dict:
    """Leave a ``with EgmStreamer(...)`` block while both arms move (the README's pattern)."""
    from .simulator import SimulatedController
    from .streamer import EgmStreamer

    start = (time.monotonic(), _cpu())
    target = _sine(0.6, 0.4)
    sim = SimulatedController((0, 0), seed=7)
    streamer = EgmStreamer(bind_address="127.0.0.1", ports=(0, 0), controller_address="127.0.0.1",
                           controller_ports=sim.ports)
    for arm in streamer.arms:
        sim.set_reference_limits(arm, streamer.limits(arm))
    try:
        with streamer:
            sim.connect(streamer.ports)
            sim.start()
            _drive(streamer, target, lambda: streamer.in_session() and _moving(streamer), 5.0)
            _drive(streamer, target, lambda: False, 1.0 if quick else 2.0)
            _drive(streamer, target, lambda: _moving(streamer), 3.0)
            end, speed = _end_state(streamer), _largest_speed(streamer)
            c0, w0 = _cpu(), time.monotonic()
        # (the block's exit: EgmStreamer.__exit__ is stop())
        at_rest = not any(np.any(streamer.snapshot(a).commanded_velocity) for a in streamer.arms)
        stop = (time.monotonic() - w0, _cpu() - c0, at_rest)
        return _row("leave `with EgmStreamer` while moving", streamer, sim, stop, end, speed, start)
    finally:
        sim.stop()


def run_faults(quick: bool = False, realtime_priority: int = 20, nominal_duration: float = 10.0,
               progress: bool = True) -> list[dict]:
    """The fault table's rows: nominal without and with SCHED_FIFO, then every Scenario."""
    rows = []
    for rt in (0, realtime_priority):
        row = run_fault(Scenario("nominal"), quick, rt, nominal_duration=nominal_duration)
        if rt:
            row["fault"] = (f"nominal, SCHED_FIFO {rt}" if row["realtime"]
                            else f"nominal, SCHED_FIFO {rt} REFUSED (default scheduling)")
        else:
            row["fault"] = "nominal, default scheduling"
        rows.append(row)
        if progress:
            print(f"  ... {row['fault']}", flush=True)
    for sc in _scenarios():
        rows.append(run_fault(sc, quick))
        if progress:
            print(f"  ... {sc.name}", flush=True)
    rows.append(run_with_exit(quick))
    return rows


def safety_ok(rows: list[dict]) -> bool:
    return all(r["step_ratio"] <= 1.0 + 1e-6 and r["violations"] == 0 and r["wrong_restarts"] == 0 and
               r["stranger_replies"] == 0 and r["at_rest"] for r in rows)


def faults_main(args) -> int:
    quick = bool(getattr(args, "quick", False))
    nominal = float(getattr(args, "duration", None) or (3.0 if quick else 10.0))
    rt = int(getattr(args, "realtime_priority", 0) or 20)
    print(f"pliant bench stream --faults (loopback, simulated YuMi controller, both arms at 250 Hz; nominal rows "
          f"{nominal:g} s; {'quick' if quick else 'full'} fault timelines)", flush=True)
    rows = run_faults(quick, rt, nominal)
    print_table(rows, FAULT_COLUMNS)
    ok = safety_ok(rows)
    print("step/allowed: largest step of a reference from the previous one over one cycle's allowed motion "
          "(velocity and acceleration limits per controller cycle), as the simulated controller judged what it "
          "received; smooth stop: streamer.stop() (what leaving `with EgmStreamer(...)` does) called while "
          "moving, until every arm's last reference is at rest")
    print(f"targets: step/allowed <= 1, no limit violations, no wrong restarts, no replies to strangers, every "
          f"stop at rest: {'met' if ok else 'MISSED'}")
    csv_path = getattr(args, "csv", None)
    if csv_path:
        _write_csv(csv_path, rows, FAULT_COLUMNS)
    return 0 if ok else 1


def _write_csv(path, rows, columns) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k, _, _ in columns])
        w.writeheader()
        w.writerows([{k: r[k] for k, _, _ in columns} for r in rows])
    print(f"wrote {path}")


def main(args) -> int:
    if getattr(args, "faults", False):
        return faults_main(args)
    duration = float(getattr(args, "duration", None) or (5.0 if getattr(args, "quick", False) else 60.0))
    if not duration > 0:
        print("pliant bench: error: --duration must be positive")
        return 2
    rt = int(getattr(args, "realtime_priority", 0) or 0)
    print(f"pliant bench stream (loopback, simulated YuMi controller, both arms at 250 Hz, {duration:g} s, "
          f"{'SCHED_FIFO priority %d' % rt if rt else 'default scheduling'})", flush=True)
    rows, summary = run(duration, realtime_priority=rt)
    if rt and not summary["realtime"]:
        print("note: SCHED_FIFO was refused (needs root or CAP_SYS_NICE); ran with default scheduling")
    print_table(rows)
    print(f"simulated controller: {summary['sim_late_cycles']} late cycles (max {summary['sim_max_lateness_ms']:.2f} ms), "
          f"thread CPU {summary['sim_cpu_percent']:.2f} %; whole process CPU {summary['process_cpu_percent']:.1f} % "
          f"(Python target loop at 100 Hz included)")
    p99_ok = all(r["lat_p99_us"] * 1e-6 < P99_TARGET for r in rows)
    missed_ok = all(r["missed"] == 0 for r in rows)
    safe = all(r["limit_violations"] == 0 for r in rows)
    print(f"targets: p99 latency < {P99_TARGET * 1e3:g} ms: {'met' if p99_ok else 'MISSED'}; "
          f"zero missed cycles: {'met' if missed_ok else 'MISSED'}; limit violations: {'none' if safe else 'SOME'}")
    csv_path = getattr(args, "csv", None)
    if csv_path:
        _write_csv(csv_path, rows, COLUMNS)
    return 0
