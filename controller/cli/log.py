"""``python -m controller log``: the harness' frame logger (`controller.bench.frame_logger`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller.bench.frame_logger import LOGGER_NICE, LoggerError, LoggerStartError, log_frames
from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import RCVBUF_BYTES, TransportError
from controller.cli.errors import EXIT_FAULTED, EXIT_OK, CliError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    log = sub.add_parser("log", help="log every frame on the bus (BLF / ASC / ...)")
    add_bus_arguments(log)
    log.add_argument("--out", required=True, type=Path, metavar="FILE",
                     help="log file (.blf, .asc, ... as can.Logger)")
    log.add_argument("--summary", type=Path, metavar="FILE", help="frame count (JSON) at exit")
    log.add_argument("--ready", type=Path, metavar="FILE", help="create FILE once listening")
    log.add_argument("--drain", type=float, default=0.3, metavar="S",
                     help="after SIGTERM, stop once the bus was quiet this long")
    log.add_argument("--nice", type=int, default=LOGGER_NICE, metavar="N",
                     help=f"niceness increment (default {LOGGER_NICE}: the nodes' deadlines "
                          "first)")
    log.set_defaults(func=cmd_log)


def cmd_log(args: argparse.Namespace) -> int:
    try:
        bus = bus_from_args(args, rcvbuf=RCVBUF_BYTES)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    try:
        log_frames(bus, args.out, args.summary, args.ready, args.drain, args.nice)
    except LoggerStartError as exc:  # nothing logged: exit 2
        raise CliError(str(exc)) from None
    except LoggerError as exc:  # logged, then stopped (a full disk): exit 1, one line
        print(f"python -m controller log: {exc}", file=sys.stderr)
        return EXIT_FAULTED
    return EXIT_OK
