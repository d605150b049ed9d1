"""``python -m controller inject``: invalid frames into a running HIL bus, from a third
process (`controller.bench.fault_injector`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller.bench.fault_injector import CIA402_FAULTS, LIVE_FAULTS, inject_live
from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.cli.errors import CliError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inject", help="inject invalid frames into a running HIL bus")
    add_bus_arguments(p)
    p.add_argument("--fault", action="append", required=True,
                   choices=(*LIVE_FAULTS, *CIA402_FAULTS),
                   help="fault class (repeatable); the CANopen ones need --node-id")
    p.add_argument("--node-id", type=int, metavar="ID",
                   help="the CiA 402 drive's node id (CANopen fault classes)")
    p.add_argument("--count", type=int, default=20, help="injections per fault class")
    p.add_argument("--rate", type=float, default=20.0, help="injections per second")
    p.add_argument("--delay", type=float, default=0.5,
                   help="seconds from the first FEEDBACK seen (or from start) to the first")
    p.add_argument("--wait-feedback", type=float, default=60.0, metavar="S",
                   help="wait up to S seconds for a FEEDBACK frame before starting (0: don't)")
    p.add_argument("--sent", type=Path, help="write the frames sent (CSV)")
    p.add_argument("--ready", type=Path, help="create FILE once the bus is open")
    p.set_defaults(func=cmd_inject)


def cmd_inject(args: argparse.Namespace) -> int:
    canopen = [k for k in args.fault if k in CIA402_FAULTS]
    if canopen and (args.node_id is None or len(canopen) != len(args.fault)):
        raise CliError("the CANopen fault classes need --node-id and cannot mix with the "
                       f"own-DBC ones: {', '.join(args.fault)}")
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    inj = None
    try:
        inj = inject_live(bus, args.fault, args.count, args.rate, args.delay,
                          args.wait_feedback, args.ready,
                          args.node_id if canopen else None)
    finally:
        if args.sent and inj is not None:
            inj.write(args.sent)
        bus.shutdown()
    print(f"fault_injector: sent {len(inj.sent)} frames", file=sys.stderr)
    return 0
