"""``pliant bench stream``: EGM streaming on loopback against the simulated controller.

Both arms at 250 Hz for --duration seconds (default 60), the streamer following a slow sine
target set from Python at 100 Hz (so the trajectory generator works every cycle). Reported per
arm: controller cycles, replies, missed cycles (cycles in which the simulated controller found
no new reference although the streamer had at least half a cycle to send one: the number that
matters on the robot), catch-up cycles (the simulator itself was stalled and ran cycles back to
back, which no real controller does), reply latency (kernel receive of the
EgmRobot to the EgmSensor leaving sendto) median / p99 / max, the user-space part of it, cycle
interval jitter, and CPU use of the socket thread; plus the simulator's own late cycles and the
whole process's CPU. Targets: p99 latency under 0.5 ms and zero missed cycles.
"""

from __future__ import annotations

import csv
import math
import resource
import time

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
    from . import YUMI_HOME, loopback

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


def print_table(rows: list[dict]) -> None:
    heads = [h for _, h, _ in COLUMNS]
    cells = [[fmt.format(r[k]) for k, _, fmt in COLUMNS] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    print("  ".join(h.rjust(w) for h, w in zip(heads, widths)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, widths)))


def main(args) -> int:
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
        with open(csv_path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[k for k, _, _ in COLUMNS])
            w.writeheader()
            w.writerows([{k: r[k] for k, _, _ in COLUMNS} for r in rows])
        print(f"wrote {csv_path}")
    return 0
