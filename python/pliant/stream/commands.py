"""``pliant stream sim`` and ``pliant stream run``.

Exit codes (as every pliant command): 0 success, 1 the streaming ran but failed (no controller,
a channel error, the target not reached in time), 2 bad arguments or input files, 130 Ctrl-C
during ``run``. ``sim`` runs until --duration or Ctrl-C and then exits 0.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """A user mistake: reported in one line, exit code 2."""


def _arms_choice(value: str) -> tuple[str, ...]:
    return {"both": ("left", "right"), "left": ("left",), "right": ("right",)}[value]


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="stream_command", metavar="{sim,run}")
    sub.required = True

    s = sub.add_parser(
        "sim", help="run a simulated YuMi controller (EGM, both arms, 250 Hz)",
        description="A simulated YuMi controller speaking the controller side of EGM: every cycle it "
                    "sends each arm's EgmRobot to the streamer and follows the references it gets back "
                    "(first-order lag, ABB joint limits). Runs until --duration or Ctrl-C (exit 0).")
    s.add_argument("--sensor-address", default="127.0.0.1", metavar="ADDR",
                   help="where the streamer runs (default 127.0.0.1)")
    s.add_argument("--sensor-ports", type=int, nargs=2, default=(6511, 6512), metavar=("LEFT", "RIGHT"),
                   help="the streamer's ports (default 6511 6512)")
    s.add_argument("--bind", default="127.0.0.1", metavar="ADDR", help="local address (default 127.0.0.1)")
    s.add_argument("--ports", type=int, nargs=2, default=(0, 0), metavar=("LEFT", "RIGHT"),
                   help="local ports the arms send from (default: free ports)")
    s.add_argument("--arms", choices=("both", "left", "right"), default="both")
    s.add_argument("--rate", type=float, default=250.0, help="cycles per second (default 250)")
    s.add_argument("--time-constant", type=float, default=0.02, metavar="S",
                   help="first-order lag of the joints (default 0.02 s)")
    for name, what in (("loss", "EgmRobot messages lost"), ("reply-loss", "EgmSensor replies ignored"),
                       ("delay-probability", "EgmRobot messages delayed by --delay"),
                       ("late", "EgmRobot messages sent --late-delay late (overtaken by later ones)"),
                       ("duplicate", "EgmRobot messages sent twice"),
                       ("reorder", "EgmRobot messages swapped with the next"),
                       ("garbage", "cycles with an extra garbage datagram"),
                       ("bad-feedback", "EgmRobot messages with impossible feedback")):
        s.add_argument(f"--{name}", type=float, default=0.0, metavar="P", help=f"fraction of {what} (default 0)")
    s.add_argument("--delay", type=float, default=0.02, metavar="S", help="delay of a spike (default 0.02 s)")
    s.add_argument("--late-delay", type=float, default=0.04, metavar="S",
                   help="delay of a late message (default 0.04 s)")
    s.add_argument("--restart-every", type=float, default=None, metavar="S",
                   help="restart both controllers (seqno back to 0) every S seconds (five restarts within "
                        "3 s are a restart storm: the streamer reports ERROR)")
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    s.add_argument("--status-every", type=float, default=1.0, metavar="S",
                   help="print a status line every S seconds (0: never)")
    s.set_defaults(stream_func=cmd_sim)

    r = sub.add_parser(
        "run", help="stream a joint target to a real or simulated controller",
        description="Stream a fixed pose or a trajectory file to the YuMi over EGM and wait until it is "
                    "reached. The controller must be running EGMRunJoint on both motion tasks. Limits, "
                    "smooth stops and the hold-on-stale rule are enforced whatever the target.",
        epilog="Target files: .npy, .csv or .txt with 14 values per row (rad, [left 1..7, right 1..7] in "
               "chain order, chain position 3 = ABB axis 7), one row = one target; rows are played at "
               "--rate. Exit codes: 0 reached, 1 failed (no controller, channel error, not reached), "
               "2 bad arguments or file, 130 interrupted.")
    r.add_argument("--controller", default="192.168.125.1", metavar="ADDR",
                   help="controller address, the only one accepted (default 192.168.125.1)")
    r.add_argument("--controller-ports", type=int, nargs=2, default=(0, 0), metavar=("LEFT", "RIGHT"),
                   help="the controller's source ports (default 0 0 = any)")
    r.add_argument("--bind", default="0.0.0.0", metavar="ADDR", help="local address (default 0.0.0.0)")
    r.add_argument("--ports", type=int, nargs=2, default=(6511, 6512), metavar=("LEFT", "RIGHT"),
                   help="local UDP ports configured on the controller (default 6511 6512)")
    r.add_argument("--arms", choices=("both", "left", "right"), default="both")
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--pose", choices=("home",), help="a named pose (home = ABB's sync pose)")
    src.add_argument("--joints", type=float, nargs=14, metavar="Q", help="14 joint values")
    src.add_argument("--file", metavar="PATH", help="a target file (see below)")
    r.add_argument("--degrees", action="store_true", help="--joints / --file values are in degrees")
    r.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="rows per second of --file (default 50)")
    r.add_argument("--velocity-scale", type=float, default=0.3, help="fraction of the YuMi velocity limits (0.3)")
    r.add_argument("--ramp-time", type=float, default=0.5, metavar="S", help="time to reach that velocity (0.5 s)")
    r.add_argument("--target-timeout", type=float, default=0.5, metavar="S")
    r.add_argument("--cycle-time", type=float, default=0.004, metavar="S",
                   help="the controller's EGM sample rate (EGMActJoint \\SampleRate; default 0.004 s); "
                        "nothing moves if the controller's measured cycle differs")
    r.add_argument("--speed-ref", action="store_true", help="also send speedRef feed-forward")
    r.add_argument("--realtime-priority", type=int, default=0, metavar="N",
                   help="SCHED_FIFO priority 1..99 of the socket threads (needs root or CAP_SYS_NICE; "
                        "default 0: normal scheduling)")
    r.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="how long to wait for the controller's first message (default 10 s)")
    r.add_argument("--timeout", type=float, default=60.0, metavar="S",
                   help="give up if the target is not reached within S seconds (default 60)")
    r.add_argument("--tolerance", type=float, default=0.5, metavar="DEG",
                   help="reached when every measured joint is within DEG of the target (default 0.5)")
    r.add_argument("--hold", type=float, default=0.0, metavar="S", help="keep holding S seconds after reaching")
    r.add_argument("--quiet", action="store_true", help="only the final line")
    r.set_defaults(stream_func=cmd_run)


def main(args) -> int:
    try:
        return args.stream_func(args)
    except UsageError as err:
        print(f"pliant stream: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as err:
        print(f"pliant stream: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except RuntimeError as err:  # e.g. a port already in use
        print(f"pliant stream: error: {err}", file=sys.stderr)
        return EXIT_FAILED


# ---------------------------------------------------------------------------------------------
def cmd_sim(args) -> int:
    from .simulator import SimulatedController

    if not args.rate > 0:
        raise UsageError("--rate must be positive")
    faults = {"loss": args.loss, "reply_loss": args.reply_loss, "delay_probability": args.delay_probability,
              "delay": args.delay, "late": args.late, "late_delay": args.late_delay, "duplicate": args.duplicate,
              "reorder": args.reorder, "garbage": args.garbage, "bad_feedback": args.bad_feedback}
    sim = SimulatedController(tuple(args.sensor_ports), sensor_address=args.sensor_address,
                              bind_address=args.bind, ports=tuple(args.ports), arms=_arms_choice(args.arms),
                              cycle_time=1.0 / args.rate, time_constant=args.time_constant, seed=args.seed,
                              **faults)
    names = {"left": "ROB_L", "right": "ROB_R"}
    arms = _arms_choice(args.arms)
    for i, arm in enumerate(("left", "right")):
        if arm in arms:
            print(f"simulated {names[arm]}: {args.bind}:{sim.ports[i]} -> {args.sensor_address}:{args.sensor_ports[i]}")
    print(f"{args.rate:g} Hz; Ctrl-C to stop", flush=True)
    sim.start()
    t0 = time.monotonic()
    last_status = last_restart = t0
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.05)
            now = time.monotonic()
            if args.restart_every and now - last_restart >= args.restart_every:
                sim.restart()
                last_restart = now
                print("restart: seqno back to 0", flush=True)
            if args.status_every and now - last_status >= args.status_every:
                last_status = now
                st = sim.statistics()
                parts = []
                for arm in arms:
                    a = st[arm]
                    parts.append(f"{names[arm]} sent {a['sent']} refs {a['received']} missed {a['missed_cycles']} "
                                 f"timeouts {a['comm_timeouts']} violations {a['limit_violations']}")
                print(f"t={now - t0:6.1f} s  " + "  |  ".join(parts), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    return EXIT_OK


# ---------------------------------------------------------------------------------------------
def _load_targets(args) -> np.ndarray:
    """(n, 14) targets in radians from --pose / --joints / --file."""
    from .yumi import YUMI_HOME

    if args.pose == "home":
        return YUMI_HOME.reshape(1, 14).copy()
    if args.joints is not None:
        rows = np.asarray(args.joints, dtype=np.float64).reshape(1, 14)
        source = "--joints"
    else:
        path = Path(args.file)
        if not path.is_file():
            raise UsageError(f"no such target file: {path}")
        try:
            if path.suffix.lower() == ".npy":
                rows = np.load(path, allow_pickle=False)
            else:
                text = path.read_text()
                rows = np.loadtxt(path, delimiter="," if "," in text else None, comments="#", ndmin=2)
        except (OSError, ValueError) as err:
            raise UsageError(f"cannot read target file {path}: {err}") from None
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim == 1:
            rows = rows.reshape(1, -1)
        if rows.ndim != 2 or rows.shape[1] != 14 or rows.shape[0] == 0:
            raise UsageError(f"{path}: need rows of 14 joint values, got shape {rows.shape}")
        source = str(path)
    if args.degrees:
        rows = np.radians(rows)
    bad = ~np.isfinite(rows)
    if bad.any():
        r, c = map(int, np.argwhere(bad)[0])
        raise UsageError(f"{source}: row {r + 1}, value {c + 1} is not finite")
    return rows


def cmd_run(args) -> int:
    from .._core.stream import ChannelState
    from .streamer import EgmStreamer

    targets = _load_targets(args)
    if not args.rate > 0:
        raise UsageError("--rate must be positive")
    arms = _arms_choice(args.arms)
    streamer = EgmStreamer(controller_address=args.controller, controller_ports=tuple(args.controller_ports),
                           bind_address=args.bind, ports=tuple(args.ports), arms=arms,
                           velocity_scale=args.velocity_scale, ramp_time=args.ramp_time,
                           target_timeout=args.target_timeout, cycle_time=args.cycle_time,
                           send_speed_ref=args.speed_ref, realtime_priority=args.realtime_priority)
    idx = np.concatenate([np.arange(7) + 7 * ("left", "right").index(a) for a in arms])
    say = (lambda *a, **k: None) if args.quiet else print
    streamer.start()
    try:
        ports = ", ".join(f"{a} {p}" for a, p in zip(("left", "right"), streamer.ports) if p is not None)
        say(f"listening on {args.bind} (ports {ports}) for the controller at {args.controller}", flush=True)
        if not streamer.wait_for_session(args.connect_timeout):
            print(f"pliant stream: error: no EGM message from {args.controller} within {args.connect_timeout:g} s "
                  f"on ports {ports}. Is RAPID running EGMRunJoint, and is the controller's UDP device set to "
                  "this computer and these ports?", file=sys.stderr)
            return EXIT_FAILED
        say("session started; streaming", flush=True)
        if args.realtime_priority and not all(streamer.statistics()[a]["realtime"] for a in arms):
            print(f"pliant stream: note: SCHED_FIFO priority {args.realtime_priority} was refused (needs root or "
                  "CAP_SYS_NICE); streaming with normal scheduling", file=sys.stderr)
        clamped = 0  # joint values clamped, over every row played (each row counted once)
        counted_rows = -1
        t0 = time.monotonic()
        period = 1.0 / args.rate
        last_print = t0
        tolerance = np.radians(args.tolerance)
        reached_at = None
        while True:
            now = time.monotonic()
            row = min(int((now - t0) / period), len(targets) - 1)
            n = streamer.set_target(targets[row])
            if row > counted_rows:
                # rows skipped between two iterations were never sent; count the one that was
                clamped += n
                counted_rows = row
            state = streamer.state
            if any(s == ChannelState.ERROR for s in state.values()):
                for arm, text in streamer.describe().items():
                    if state[arm] == ChannelState.ERROR:
                        print(f"pliant stream: error: {text}", file=sys.stderr)
                return EXIT_FAILED
            if any(s == ChannelState.WAITING for s in state.values()):
                print("pliant stream: error: the controller stopped sending (EGM ended or the connection dropped)",
                      file=sys.stderr)
                return EXIT_FAILED
            goal = streamer.target
            error = np.max(np.abs(streamer.measured[idx] - goal[idx]))
            if row == len(targets) - 1 and np.array_equal(streamer.commanded[idx], goal[idx]) and error <= tolerance:
                reached_at = reached_at or now
                if now - reached_at >= args.hold:
                    break
            if now - t0 > args.timeout:
                print(f"pliant stream: error: target not reached within {args.timeout:g} s "
                      f"(largest error {np.degrees(error):.2f} deg)", file=sys.stderr)
                return EXIT_FAILED
            if now - last_print >= 0.5:
                last_print = now
                say(f"t={now - t0:6.2f} s  row {row + 1}/{len(targets)}  "
                    f"{' '.join(f'{k}={v.name}' for k, v in state.items())}  error {np.degrees(error):7.3f} deg",
                    flush=True)
                for arm, text in streamer.describe().items():
                    if state[arm] == ChannelState.SUSPENDED:
                        say(f"  {text}", flush=True)
            time.sleep(0.01)
        if clamped:
            say(f"note: {clamped} joint values were clamped to the joint limits")
        print(f"reached in {reached_at - t0:.2f} s (largest error {np.degrees(error):.3f} deg)", flush=True)
        return EXIT_OK
    except KeyboardInterrupt:
        print("interrupted: stopping the arms", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        # brake to rest before closing the sockets; the controller then times out on its own
        if not streamer.stop():
            print("pliant stream: warning: the arms were not at rest when the stop timed out", file=sys.stderr)
