"""``python -m controller run``: the controller node on a CAN bus (`controller.node`), with
this project's frames (``--drive friction-hil``) or a CiA 402 drive over CANopen
(``--drive cia402 --node-id N [--eds FILE]``), optionally from an axis configuration file
(``--config axis.toml``, `controller.cli.axis_config`; flags win over the file), or with
its options in one strict JSON document (``--config-json FILE``, what the HIL harness
writes: `controller.runtime.node_options`).

Imports the control law, the fixed-point step, the drive profiles, the bus and the
runtime only: nothing of the plant emulator, scipy or matplotlib is loaded by a
controller that would run on a target (the CiA 402 profile and canopen only with
``--drive cia402``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path
from typing import Any

from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.cli.args import add_control_arguments, control_from_args
from controller.cli.axis_config import load_axis_config
from controller.cli.errors import EXIT_CODES_HELP, EXIT_USAGE, CliError
from controller.cli.nodes import PROG  # python -m controller, not friction-hil
from controller.drives.base import DEFAULT_PROFILE, PROFILES, DriveError, NodeProfile, node_profile
from controller.node import ControllerNode, Limits, NodeConfig
from controller.runtime.node_options import add_config_json_argument
from controller.runtime.process import run_node
from controller.runtime.realtime import DEFAULT_PRIORITY, parse_priority
from controller.runtime.records import OutputError
from controller.runtime.timing import LOCKSTEP_WINDOW_S

log = logging.getLogger("controller")

#: Options an axis configuration file may set, with the defaults they have without one.
FILE_DEFAULTS: dict[str, Any] = {
    "interface": None, "channel": None, "bitrate": None, "drive": DEFAULT_PROFILE,
    "node_id": None, "master_id": 127, "eds": None, "fault_reset": False, "encoder": None,
    "rated_torque": None, "force_per_torque": None, "task": None, "controller": "pid",
    "arith": "float", "rate": 1000.0, "duration": None, "pe": [],
    "force_limit": Limits.force, "x_min": Limits.x_min, "x_max": Limits.x_max,
    "v_max": Limits.v_max, "stale_cycles": 10, "drive_heartbeat": 0.1,
    "drive_heartbeat_timeout": 0.35, "master_heartbeat": 0.1,
    "master_heartbeat_timeout": 0.35, "rpdo_timeout_cycles": 10, "torque_tolerance": 1.0,
}


def add_subparser(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser("run", help="controller node (event-driven on the drive's feedback)",
                         epilog=EXIT_CODES_HELP)
    add_run_arguments(run)
    run.set_defaults(func=cmd_run)


def add_run_arguments(run: argparse.ArgumentParser) -> None:
    add_config_json_argument(run)
    run.add_argument("--config", metavar="AXIS.TOML",
                     help="axis configuration file (TOML: [bus], [drive], [controller], "
                          "[safety]); flags given here win over it")
    add_bus_arguments(run)
    add_control_arguments(run)
    for dest, help_text in (("task", "baseline task (or [controller] task in --config)"),
                            ("duration", "stop after this much simulated time [s] "
                                         "(default: run until stopped)")):
        action = run._option_string_actions[f"--{dest}"]
        action.required, action.help = False, help_text
    g = run.add_argument_group("drive")
    g.add_argument("--drive", choices=tuple(PROFILES),
                   help="drive profile: friction-hil (this project's DBC frames, default) "
                        "or cia402 (CANopen CiA 402 cyclic synchronous torque)")
    g.add_argument("--node-id", type=int, metavar="ID", help="cia402: the drive's node id")
    g.add_argument("--master-id", type=int, metavar="ID",
                   help="cia402: the master's node id for its heartbeat (default 127)")
    g.add_argument("--eds", metavar="FILE",
                   help="cia402: the drive's EDS (default: this project's emulated drive)")
    g.add_argument("--fault-reset", action="store_true", default=None,
                   help="cia402: reset a drive that is in FAULT (else the run refuses)")
    g.add_argument("--c-cycle", action="store_true",
                   help="friction-hil, --controller adaptive --arith fixed, --lockstep: "
                        "every received frame "
                        "goes to the firmware's C frame layer (firmware_ref/fc_cycle.c, "
                        "built with make) and exactly the frames it returns are sent; the "
                        "node records and cross-checks its results")
    s = run.add_argument_group("safety")
    s.add_argument("--stale-cycles", type=int, metavar="CYCLES",
                   help="latch a fault after this many periods without valid feedback "
                        "(stopped or invalid; 1..127, default 10)")
    s.add_argument("--stale-timeout", type=float, default=None, metavar="S",
                   help="stale after S wall seconds instead of --stale-cycles")
    s.add_argument("--lockstep", action="store_true",
                   help="the drive waits for every answer (friction-hil: no wall-clock "
                        "tick rate; cia402: the master sends each SYNC after its command)")
    s.add_argument("--lockstep-timeout", type=float, default=LOCKSTEP_WINDOW_S, metavar="S",
                   help="lockstep: every wall-clock supervision window (stale feedback, "
                        "the drive's heartbeat and set-up steps, cia402) is this long, so "
                        "a slow machine never trips one (default %(default)g s)")
    s.add_argument("--force-limit", type=float, metavar="NEWTON",
                   help=f"latch a fault when |u| exceeds this [N] (default {Limits.force:g}; "
                        "the law saturates at controller.force_limit, 1 kN: the lower "
                        "one bounds the command; cia402: the drive's 0x6072 is set just "
                        "above it)")
    s.add_argument("--x-min", type=float, metavar="METRE",
                   help=f"latch a fault below this position [m] (default {Limits.x_min:g})")
    s.add_argument("--x-max", type=float, metavar="METRE",
                   help=f"latch a fault above this position [m] (default {Limits.x_max:g})")
    s.add_argument("--v-max", type=float, metavar="M_PER_S",
                   help=f"latch a fault above this |velocity| [m/s] (default "
                        f"{Limits.v_max:g}); every limit lies inside what the wire "
                        "carries")
    s.add_argument("--idle-exit", type=float, default=None, metavar="S",
                   help="exit after S seconds without any frame")
    o = run.add_argument_group("outputs and process")
    o.add_argument("--log", type=Path, metavar="FILE", help="per-cycle record (CSV)")
    o.add_argument("--summary", type=Path, metavar="FILE", help="run summary (JSON)")
    o.add_argument("--ready", type=Path, metavar="FILE", help="create FILE once listening")
    o.add_argument("--cpu", type=int, action="append", metavar="CPU",
                   help="pin to this CPU (repeatable)")
    o.add_argument("--rt-priority", default="auto", metavar="auto|P",
                   help="auto (default): SCHED_FIFO "
                        f"{DEFAULT_PRIORITY} and locked memory where this user may, in real "
                        "time (lockstep: normal scheduling), else one line says why not; "
                        "P: SCHED_FIFO P; 0: normal scheduling")
    for dest in ("controller", "arith", "rate"):  # None: not given, the file may say
        run._option_string_actions[f"--{dest}"].default = None


def merged(args: argparse.Namespace) -> argparse.Namespace:
    """The command line over the axis configuration file over the defaults (a
    --bus-config file replaces the axis file's [bus] section)."""
    file = load_axis_config(args.config) if args.config else {}
    if args.bus_config:  # a python-can config file describes the whole bus: not [bus]
        file = {k: v for k, v in file.items() if k not in ("interface", "channel", "bitrate")}
    out = argparse.Namespace(**vars(args))
    for dest, default in FILE_DEFAULTS.items():
        given = getattr(args, dest, None)
        if dest == "pe":
            given = given or None
        setattr(out, dest, given if given is not None else file.get(dest, default))
    out.overrides = [*file.get("params", []), *args.overrides]  # the command line last
    if out.task is None:
        raise CliError("--task is required (or [controller] task in --config)")
    return out


def cmd_run(args: argparse.Namespace, make_law: Any = None) -> int:
    """The node; `make_law(limits, spec, wire_note) -> (law, ticks)`, if given, replaces the
    spec's control law and the duration (``python -m controller identify``)."""
    a = merged(args)
    duration = a.duration
    a.duration = duration if duration is not None else 1.0  # validated placeholder
    spec = control_from_args(a)
    profile = node_profile(a.drive)
    try:
        profile.refuse(a)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if a.c_cycle:
        check_c_cycle(a, make_law, profile)
    try:
        setup = profile.setup(a)  # the limits against what the profile's wire carries
        limits = Limits(a.force_limit, a.x_min, a.x_max, a.v_max, wire=setup.wire)
        rt_priority = parse_priority(a.rt_priority)
        cfg = NodeConfig(spec, round(duration * spec.rate_hz) if duration is not None
                         else None, a.stale_cycles, a.stale_timeout, limits, a.idle_exit,
                         wall_clock_ticks=not a.lockstep, lockstep_timeout=a.lockstep_timeout)
        period_ns = round(1e9 * cfg.dt)
        setup.check(limits)
        law = None
        if make_law is not None:
            law, ticks = make_law(limits, spec, setup.scaling)
            cfg = dataclasses.replace(cfg, ticks=ticks)
        else:  # the task starts where the axis stands, in the room the window has
            cfg = dataclasses.replace(cfg, relative_start=True,
                                      extent=task_room(spec, duration, limits, a))
        parts = None  # bus -> (drive, law): the C frame layer brings both
        if a.c_cycle:
            parts = c_cycle_node(cfg, period_ns)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        bus = bus_from_args(a)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    if parts is not None:
        drive, law = parts(bus)
    else:
        drive = setup.drive(bus, period_ns, cfg.wall_clock_ticks)
    node = ControllerNode(bus, cfg, drive, law)

    def rearm() -> None:
        node.rearm_requested = True

    try:
        rc = run_node(node, bus, rearm, a.ready, a.log, a.summary, a.cpu, rt_priority,
                      a.lockstep, "controller")
    except DriveError as exc:
        print(f"{PROG} run: error: the drive could not be brought up: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OutputError as exc:
        raise CliError(str(exc)) from None
    print(closing_line(node, rc), file=sys.stderr)
    return rc


def check_c_cycle(a: argparse.Namespace, make_law: Any, profile: NodeProfile) -> None:
    """--c-cycle runs the firmware's frame layer: this project's frames, its fixed-point
    step, lockstep (fc_cycle counts time in calls; the drive waits for every answer)."""
    if make_law is not None:
        raise CliError("--c-cycle is for python -m controller run (the C cycle runs the "
                       "adaptive step, not an identification)")
    if not profile.c_cycle:
        speak = [name for name in PROFILES if node_profile(name).c_cycle]
        raise CliError(f"--c-cycle needs --drive {' or '.join(speak)}, not {a.drive}")
    for ok, need in (((a.arith == "fixed" and a.controller == "adaptive"),
                      "--controller adaptive --arith fixed (the firmware step)"),
                     (a.lockstep, "--lockstep (fc_cycle counts time in calls: one a frame)")):
        if not ok:
            raise CliError(f"--c-cycle needs {need}")


def c_cycle_node(cfg: NodeConfig, period_ns: int) -> Any:
    """The drive factory of a node on the C frame layer (libfc.so built by make): the
    drive and its law (`CCycleLaw`, the node's view of the C step's results)."""
    from controller.drives.own_c import CCycleDrive, CCycleLaw
    from controller.fixed.c_cycle import CCycleLib

    try:
        lib = CCycleLib()
    except (OSError, RuntimeError) as exc:
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        raise CliError(f"--c-cycle: cannot build or load firmware_ref's libfc.so: "
                       f"{lines[0]}") from None

    def factory(bus: Any) -> tuple[Any, Any]:
        drive = CCycleDrive(bus, cfg.spec, period_ns, cfg.limits, cfg.relative_start,
                            cfg.extent, lib)
        return drive, CCycleLaw(cfg.spec, drive)

    return factory


UNBOUNDED_S = 600.0  # a run without --duration: the task's room over this long


def task_room(spec: Any, duration: float | None, limits: Limits, a: argparse.Namespace
              ) -> tuple[float, float]:
    """The room the task needs relative to its start, p.e. included; CliError if it is
    wider than the window (a run without a duration: over `UNBOUNDED_S`)."""
    from controller.law.reference import extent

    lo, hi = extent(spec.reference(), duration if duration is not None else UNBOUNDED_S,
                    spec.dt if duration is not None else max(spec.dt, 0.01))
    if hi - lo > limits.x_max - limits.x_min:
        where = f" (from {a.config})" if a.config else ""
        span = f"{duration:g} s" if duration is not None else f"{UNBOUNDED_S:g} s (no --duration)"
        raise CliError(f"task {spec.task!r}{where} needs {(hi - lo) * 1e3:.1f} mm of travel "
                       f"over {span}, p.e. included ([{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm from "
                       f"its start), more than the window [{limits.x_min * 1e3:g}, "
                       f"{limits.x_max * 1e3:g}] mm: shorten it, or pick a task that fits")
    return lo, hi


def closing_line(node: ControllerNode, rc: int) -> str:
    """The run's timing, the node's wake-up lateness (the kernel's receive timestamp of
    each feedback to the node holding it: what the platform gave the event-driven loop)
    and its scheduling; then the run in one line: cycles, answers later than a period,
    faults, exit code."""
    s = node.summary()
    faults = "; ".join(f"{ev.fault} at tick {ev.tick}" for ev in s.fault_events)
    head = (f"{PROG} run: {s.cycles} cycles at {s.rate_hz:g} Hz, {node.late} answered later "
            f"than a period (deadline misses), {s.behind} behind; "
            f"{'faults: ' + faults if faults else 'no faults'}; exit {rc}")
    q, rt = s.rx_queue_us, s.realtime
    wake = (f"wake-up after the feedback us p50 {q.p50:.0f} p99 {q.p99:.0f} p99.9 "
            f"{q.p99_9:.0f} max {q.max:.0f}" if q is not None and q.n else
            "no feedback timed")
    sched = rt.got() if rt is not None else "scheduling not tuned"
    return f"{PROG} run timing: {wake}; {sched}\n{head}"
