"""``python -m controller run``: the controller node on a CAN bus (`controller.node`).

Imports the control law, the fixed-point step, the bus and the runtime only: nothing of
the plant emulator, scipy or matplotlib is loaded by a controller that would run on a
target.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.cli.args import add_control_arguments, control_from_args
from controller.cli.errors import EXIT_CODES_HELP, CliError
from controller.node import ControllerNode, Limits, NodeConfig, parse_overrun
from controller.runtime.process import run_node


def add_subparser(sub: argparse._SubParsersAction) -> None:
    run = sub.add_parser("run", help="controller node (event-driven on FEEDBACK)",
                         epilog=EXIT_CODES_HELP)
    add_bus_arguments(run)
    add_control_arguments(run)
    duration = run._option_string_actions["--duration"]
    duration.required, duration.default = False, None
    duration.help = "stop after this much simulated time [s] (default: run until stopped)"
    run.add_argument("--stale-cycles", type=int, default=10, metavar="CYCLES",
                     help="latch a fault after this many periods without valid FEEDBACK "
                          "(stopped or invalid; 1..127, default 10)")
    run.add_argument("--stale-timeout", type=float, default=None, metavar="S",
                     help="stale after S wall seconds instead (lockstep)")
    run.add_argument("--lockstep", action="store_true",
                     help="the drive waits for every answer (no wall-clock tick rate)")
    run.add_argument("--force-limit", type=float, default=Limits.force, metavar="NEWTON",
                     help=f"latch a fault when |u| exceeds this [N] (default {Limits.force:g}; "
                          "the law saturates at controller.force_limit, 1 kN: the lower "
                          "one bounds the command)")
    run.add_argument("--x-min", type=float, default=Limits.x_min, metavar="METRE",
                     help=f"latch a fault below this position [m] (default {Limits.x_min:g})")
    run.add_argument("--x-max", type=float, default=Limits.x_max, metavar="METRE",
                     help=f"latch a fault above this position [m] (default {Limits.x_max:g})")
    run.add_argument("--v-max", type=float, default=Limits.v_max, metavar="M_PER_S",
                     help=f"latch a fault above this |velocity| [m/s] (default "
                          f"{Limits.v_max:g}); every limit lies inside the wire's +-4 m, "
                          "+-4 m/s")
    run.add_argument("--idle-exit", type=float, default=None, metavar="S",
                     help="exit after S seconds without any frame")
    run.add_argument("--log", type=Path, metavar="FILE", help="per-cycle record (CSV)")
    run.add_argument("--summary", type=Path, metavar="FILE", help="run summary (JSON)")
    run.add_argument("--ready", type=Path, metavar="FILE", help="create FILE once listening")
    run.add_argument("--cpu", type=int, action="append", metavar="CPU",
                     help="pin to this CPU (repeatable)")
    run.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (root)")
    run.add_argument("--overrun", action="append", default=[], metavar="TICK:US",
                     help="timing fault for tests: busy-wait US microseconds before "
                          "answering TICK (repeatable)")
    run.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    duration = args.duration
    args.duration = duration if duration is not None else 1.0  # validated placeholder
    spec = control_from_args(args)
    try:
        cfg = NodeConfig(spec, round(duration * spec.rate_hz) if duration is not None
                         else None, args.stale_cycles, args.stale_timeout,
                         Limits(args.force_limit, args.x_min, args.x_max, args.v_max),
                         args.idle_exit, dict(parse_overrun(o) for o in args.overrun),
                         wall_clock_ticks=not args.lockstep)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    node = ControllerNode(bus, cfg)

    def rearm() -> None:
        node.rearm_requested = True

    return run_node(node, bus, rearm, args.ready, args.log, args.summary, args.cpu,
                    args.rt_priority)
