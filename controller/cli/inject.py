"""``python -m controller inject``: invalid frames into a running HIL bus, from a third
process (`controller.bench.fault_injector`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller.bench.fault_injector import (
    CIA402_FAULTS,
    EVERY_CYCLES,
    LIVE_FAULTS,
    START_CYCLES,
    Injector,
    InjectorLagged,
    inject_live,
)
from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.cli.errors import CliError
from controller.runtime.process import Stop, install_signal_handlers


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inject", help="inject invalid frames into a running HIL bus")
    add_bus_arguments(p)
    p.add_argument("--fault", action="append", required=True,
                   choices=(*LIVE_FAULTS, *CIA402_FAULTS),
                   help="fault class (repeatable); the CANopen ones need --node-id")
    p.add_argument("--node-id", type=int, metavar="ID",
                   help="the CiA 402 drive's node id (CANopen fault classes)")
    p.add_argument("--count", type=int, default=20, help="injections per fault class")
    p.add_argument("--start", type=int, default=START_CYCLES, metavar="N",
                   help="loop cycles (FEEDBACK, or the drive's TPDO1 in OPERATION ENABLED) "
                   "from the first seen to the first round (default %(default)s)")
    p.add_argument("--every", type=int, default=EVERY_CYCLES, metavar="N",
                   help="loop cycles between rounds (default %(default)s)")
    p.add_argument("--wait-cycle", type=float, default=60.0, metavar="S",
                   help="give up when the loop sends no cycle for S seconds (exit 1)")
    p.add_argument("--sent", type=Path, help="write the frames sent (CSV)")
    p.add_argument("--ready", type=Path, help="create FILE once the bus is open")
    p.set_defaults(func=cmd_inject)


def cmd_inject(args: argparse.Namespace) -> int:
    if args.count < 0 or args.start < 0 or args.every < 1 or args.wait_cycle <= 0:
        raise CliError("--count and --start must be >= 0, --every >= 1, --wait-cycle > 0")
    canopen = [k for k in args.fault if k in CIA402_FAULTS]
    if canopen and (args.node_id is None or len(canopen) != len(args.fault)):
        raise CliError("the CANopen fault classes need --node-id and cannot mix with the "
                       f"own-DBC ones: {', '.join(args.fault)}")
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    inj = Injector(bus)
    install_signal_handlers(lambda: None)  # the harness stops a lagging injector (SIGTERM)
    try:
        inject_live(bus, args.fault, args.count, args.wait_cycle, args.start, args.every,
                    args.ready, args.node_id if canopen else None, inj)
    except InjectorLagged as exc:
        print(f"fault_injector: {exc}", file=sys.stderr)
        return 1
    except Stop:
        print(f"fault_injector: stopped after {len(inj.sent)} frames", file=sys.stderr)
        return 1
    finally:
        if args.sent:
            inj.write(args.sent)
        bus.shutdown()
        print(f"fault_injector: sent {len(inj.sent)} frames", file=sys.stderr)
    return 0
