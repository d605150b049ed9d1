"""``friction-hil hil``: the drive emulator and the controller as processes on a CAN bus."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from controller.bench.closed_loop import Trace
from controller.bench.hil import run_hil
from controller.bench.processes import LOG_FILE, HilError, HilStartError
from controller.bench.profiles import PROFILES, HilConfig
from controller.bench.summary import FaultsInfo, HilSummary
from controller.bus.transport import TransportError
from controller.cli.args import check_out_dir
from controller.cli.errors import (
    EXIT_CODES_HELP,
    EXIT_FAULTED,
    EXIT_OK,
    PROG,
    CliError,
)
from controller.cli.progress import add_progress_argument, progress_for
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args
from controller.drives.base import DEFAULT_PROFILE
from controller.node import Limits
from controller.runtime.realtime import DEFAULT_PRIORITY, parse_priority
from controller.runtime.records import OutputError, check_writable, json_text


def add_hil_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_arguments(p)
    g = p.add_argument_group("HIL")
    g.add_argument("--drive", choices=tuple(PROFILES), default=DEFAULT_PROFILE,
                   help="the profile both nodes speak: friction-hil (this project's DBC "
                        "frames) or cia402 (CANopen CiA 402 cyclic synchronous torque: the "
                        "emulator is a CiA 402 drive, the controller its master)")
    g.add_argument("--node-id", type=int, default=5, metavar="ID",
                   help="cia402: the emulated drive's node id (default 5)")
    g.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime: the drive keeps its tick schedule and holds the last "
                        "command on a miss; lockstep: the drive waits for each tick's "
                        "command (deterministic, equals the offline bench bit for bit)")
    g.add_argument("--transport", choices=("auto", "socketcan", "udp-loopback"),
                   default="auto", help="auto: vcan0 if usable, else udp_multicast on lo "
                                        "in a private network namespace")
    g.add_argument("--channel", default="vcan0", help="SocketCAN channel (default vcan0)")
    g.add_argument("--out", default="out/hil", metavar="DIR",
                   help="output folder (an earlier run's files in it are removed once the "
                        "bus is up)")
    g.add_argument("--frame-log", metavar="FILE", default=None,
                   help=f"the frame log (BLF), e.g. on a disk of its own (default "
                        f"OUT/{LOG_FILE}); a write that fails ends the run, named")
    g.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    g.add_argument("--stale-cycles", type=int, default=10, metavar="CYCLES",
                   help="controller: latch a fault after this many periods without valid "
                        "FEEDBACK (default 10)")
    g.add_argument("--cmd-timeout-cycles", type=int, default=10, metavar="CYCLES",
                   help="drive: safe torque off after this many periods without a new "
                        "valid FORCE_CMD (default 10)")
    g.add_argument("--force-limit", type=float, default=Limits.force, metavar="NEWTON",
                   help="controller: latch a fault when |u| exceeds this [N] (default "
                        f"{Limits.force:g}; the law itself saturates at "
                        "controller.force_limit, 1 kN: the lower one bounds the command)")
    g.add_argument("--x-min", type=float, default=Limits.x_min, metavar="METRE",
                   help=f"controller: latch a fault below this position [m] (default "
                        f"{Limits.x_min:g})")
    g.add_argument("--x-max", type=float, default=Limits.x_max, metavar="METRE",
                   help=f"controller: latch a fault above this position [m] (default "
                        f"{Limits.x_max:g})")
    g.add_argument("--v-max", type=float, default=Limits.v_max, metavar="M_PER_S",
                   help=f"controller: latch a fault above this |velocity| [m/s] (default "
                        f"{Limits.v_max:g}); every limit lies inside the wire's +-4 m, "
                        "+-4 m/s")
    g.add_argument("--spin-us", type=float, default=None, metavar="US",
                   help="drive polls this long before each tick (default 200, 0 on 1 CPU)")
    g.add_argument("--pin-cpus", action="store_true", help="pin drive and controller to CPUs")
    g.add_argument("--rt-priority", default="auto", metavar="auto|P",
                   help=f"both nodes: auto (default): SCHED_FIFO {DEFAULT_PRIORITY} and "
                        "locked memory where this user may (root or CAP_SYS_NICE / "
                        "RLIMIT_RTPRIO, CAP_IPC_LOCK / RLIMIT_MEMLOCK), in real time only, "
                        "else normal scheduling and one line each why; P: SCHED_FIFO P; 0: "
                        "normal scheduling")
    g.add_argument("--start-delay", type=float, default=0.5, metavar="S",
                   help="real time: from the drive's start to tick 0, 0..60 s (default 0.5)")
    g.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wall-clock limit of the run (default: from the duration)")
    g.add_argument("--no-plot", dest="plot", action="store_false", help="skip trace.png")
    add_progress_argument(g)  # type: ignore[arg-type]
    g.add_argument("--sentinel", action=argparse.BooleanOptionalAction, default=True,
                   help="real time (default on where SCHED_FIFO 99 is allowed): stall "
                        "sentinels (SCHED_FIFO 99, one per CPU, a wake-up every 2-5 ms) "
                        "measure the platform beside the run and split the misses into "
                        "loop and platform ones; --no-sentinel: not measured (their "
                        "wake-ups perturb a 1 kHz loop a little)")
    g.add_argument("--c-cycle", action="store_true",
                   help="lockstep, --controller adaptive --arith fixed: the controller "
                        "hands every frame to the firmware's C frame layer (fc_cycle) and "
                        "sends what it returns (python -m controller run --c-cycle)")


def config_from_args(args: argparse.Namespace) -> HilConfig:
    scenario = scenario_from_args(args)
    check_out_dir(args.out, ("summary.json", "trace.csv", "trace.png", "timing.csv", LOG_FILE))
    if args.frame_log is not None:
        try:
            check_writable(args.frame_log, "--frame-log")
        except OutputError as exc:
            raise CliError(str(exc)) from None
    try:
        limits = Limits(args.force_limit, args.x_min, args.x_max, args.v_max)
        return HilConfig(scenario, args.mode, args.transport, args.channel, args.stale_cycles,
                         args.cmd_timeout_cycles, limits, args.spin_us, args.timeout,
                         args.pin_cpus, parse_priority(args.rt_priority), args.start_delay,
                         args.plot,
                         sentinel=args.sentinel, drive=args.drive,
                         node_id=args.node_id, c_cycle=args.c_cycle,
                         frame_log=args.frame_log)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def format_hil(m: HilSummary, upto_fault: tuple[float, float] | None = None,
               planned: int | None = None) -> str:
    """The run's figures; after a fault, the tick it faulted at, the cycles controlled (of
    the `planned` ones) and `upto_fault` (max |e|, rms e [m] before the fault) in place of
    the second half's."""
    t = m.turnaround_us
    e = m.metrics
    head = f"HIL {m.hil.mode} on {m.hil.bus}: "
    k = first_fault_tick(m.faults)
    if not m.faulted:
        head += f"{m.n_steps} cycles at {m.run.rate_hz:g} Hz"
        errors = (f"second half: max |e| {100 * e.max_abs_error_m:.3f} cm, "
                  f"rms {100 * e.rms_error_m:.3f} cm\n")
    elif k is None:
        codes = ", ".join(f"{name} {rc}" for name, rc in m.exit_codes.items())
        head += (f"FAULTED ({codes or 'no fault event'}), {m.n_steps} drive ticks at "
                 f"{m.run.rate_hz:g} Hz")
        errors = "no tracking figures: the run faulted\n"
    else:
        head += (f"FAULTED at tick {k} (t = {k / m.run.rate_hz:.3f} s): {k} of "
                 f"{planned or m.n_steps} cycles controlled at {m.run.rate_hz:g} Hz")
        errors = ("" if upto_fault is None else
                  f"up to the fault (0 to {k / m.run.rate_hz:.3f} s): max |e| "
                  f"{100 * upto_fault[0]:.3f} cm, rms {100 * upto_fault[1]:.3f} cm\n")
    return (head + f", {m.deadline_misses} deadline misses\n"
            f"turnaround us p50 {t.p50:.0f} p99 {t.p99:.0f} p99.9 {t.p99_9:.0f} "
            f"max {t.max:.0f}\n" + errors + format_faults(m.faults) + realtime_text(m))


def first_fault_tick(faults: FaultsInfo) -> int | None:
    """The first tick either node latched a fault at (None: no fault event)."""
    ticks = [ev.tick for ev in faults.controller]
    if faults.drive is not None:
        ticks.append(faults.drive.tick)
    return min(ticks) if ticks else None


def errors_before(trace: Trace, k: int) -> tuple[float, float] | None:
    """(max |e|, rms e) [m] of the error to the nominal trajectory over ticks 0..k-1."""
    if k < 1:
        return None
    e = trace["xd_nom"][:k] - trace["x"][:k]
    return float(np.max(np.abs(e))), math.sqrt(float(np.mean(e * e)))


def realtime_text(m: HilSummary) -> str:
    """A real-time run's closing lines: its misses next to the platform's over the same
    window, and how the nodes were scheduled ("" in lockstep)."""
    rt = m.realtime
    if m.hil.mode != "realtime" or rt is None:
        return ""
    return f"\n{rt.text()}\n{rt.scheduling_text()}"


def format_faults(faults: FaultsInfo) -> str:
    """One line per latched fault of either node, or 'no faults'."""
    lines = [f"controller FAULT at tick {ev.tick}: {ev.fault}: {ev.reason}"
             for ev in faults.controller]
    if faults.drive is not None:
        lines.append(f"drive SAFE_STOP at tick {faults.drive.tick}: {faults.drive.reason}")
    return "\n".join(lines) if lines else "no faults"


def cmd_hil(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    bar = progress_for(args, f"HIL {cfg.mode} {cfg.scenario.task}/{cfg.scenario.controller} ")
    try:
        result = run_hil(cfg, args.out, notice=lambda s: print(s, file=sys.stderr),
                         progress=bar)
    except (HilStartError, TransportError) as exc:
        raise CliError(str(exc)) from None
    except HilError as exc:
        print(f"{PROG} hil: run failed: {exc}", file=sys.stderr)
        print(f"{PROG} hil: {args.out}/summary.json says why; the nodes' files are beside it",
              file=sys.stderr)
        return EXIT_FAULTED
    if bar is not None:
        bar(1.0)
    k = first_fault_tick(result.summary.faults) if result.summary.faulted else None
    if cfg.plot:
        from controller.analysis.outputs import scenario_title
        from controller.analysis.plots import plot_hil_trace

        title = scenario_title(result.summary.run) + f" (HIL {cfg.mode}" + (
            f", faulted at {k / cfg.scenario.rate_hz:.3f} s)" if k is not None else ")")
        plot_hil_trace(result.trace, result.out / "trace.png", title, result.drive,
                       result.summary)
    if args.json:
        print(json_text(result.summary, indent=None))
    else:
        print(format_hil(result.summary,
                         errors_before(result.trace, k) if k is not None else None,
                         cfg.scenario.n_steps))
        print(f"wrote {result.out}/: {cfg.frame_log or LOG_FILE}, timing.csv, trace.csv, "
              "summary.json" + (", trace.png" if cfg.plot else ""))
    return EXIT_FAULTED if result.summary.faulted else EXIT_OK


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hil", help="HIL run: plant emulator and controller as CAN nodes",
                       description="Run one task with the drive emulator and the controller "
                                   "as separate processes on a CAN bus.",
                       epilog=EXIT_CODES_HELP)
    add_hil_arguments(p)
    p.set_defaults(func=cmd_hil)

