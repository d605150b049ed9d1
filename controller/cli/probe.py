"""``python -m controller probe``: look at a CiA 402 drive without moving it.

    python -m controller probe --config axis.toml [--seconds 30] [--every 0.2]

By SDO only (no NMT command, no PDO, no controlword: the drive's state is not touched):
device type, name, supported modes, state and error code once, then position actual
(0x6064) in increments and in metres (the configured scaling) and velocity actual
(0x606C) every `--every` seconds. Move the axis by hand by a known distance and compare:
the metres printed must follow (the first check of a new axis configuration).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from controller.bus.canopen import cia402, eds
from controller.bus.canopen.cia402 import AxisScaling
from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.cli.axis_config import load_axis_config
from controller.cli.errors import EXIT_CODES_HELP, EXIT_USAGE, CliError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("probe", help="read a CiA 402 drive's position by SDO (no motion)",
                       description=__doc__.split("\n\n")[0], epilog=EXIT_CODES_HELP)
    p.add_argument("--config", metavar="AXIS.TOML", help="axis configuration file")
    add_bus_arguments(p)
    p.add_argument("--node-id", type=int, metavar="ID", help="the drive's node id")
    p.add_argument("--eds", metavar="FILE", help="the drive's EDS (default: the project's)")
    p.add_argument("--seconds", type=float, default=30.0, metavar="S",
                   help="how long to watch (default 30; Ctrl-C ends it too)")
    p.add_argument("--every", type=float, default=0.2, metavar="S",
                   help="seconds between two readings (default 0.2)")
    p.set_defaults(func=cmd_probe)


def cmd_probe(args: argparse.Namespace) -> int:
    import canopen

    file = load_axis_config(args.config) if args.config else {}
    bus_keys = () if args.bus_config else ("interface", "channel", "bitrate")
    for dest in (*bus_keys, "node_id", "eds"):
        if getattr(args, dest, None) is None and dest in file:
            setattr(args, dest, file[dest])
    if args.node_id is None:
        raise CliError("probe needs --node-id (or [drive] node_id in --config)")
    if not (args.every > 0 and args.seconds > 0):
        raise CliError("--every and --seconds must be > 0")
    try:
        od = eds.load_od(Path(args.eds) if args.eds else None, args.node_id)
    except (OSError, ValueError, KeyError) as exc:
        raise CliError(f"cannot read the EDS: {exc}") from None
    given = [file.get(k) for k in ("encoder", "rated_torque", "force_per_torque")]
    try:
        scaling = AxisScaling(*given) if all(v is not None for v in given) else \
            eds.default_scaling(od)
    except (KeyError, ValueError) as exc:
        raise CliError(f"no axis scaling: {exc} (give [drive] encoder, rated_torque and "
                       "force_per_torque)") from None
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    network = canopen.Network(bus)
    node = network.add_node(args.node_id, od)
    network.connect()
    try:
        def read(index: int) -> object:
            return node.sdo[index].raw

        device = read(eds.DEVICE_TYPE)
        statusword = read(eds.STATUSWORD)
        state = cia402.state_of(statusword)
        code = read(eds.ERROR_CODE)
        print(f"node {args.node_id}: device type 0x{device:08X}, supported modes "
              f"0x{read(eds.SUPPORTED_MODES):08X}, statusword 0x{statusword:04X} "
              f"({state.label if state else 'no state'}), error code 0x{code:04X} "
              f"({cia402.error_text(code)})")
        print(f"scaling: {scaling.increments_per_m} increments per metre; move the axis by "
              "hand and compare")
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            pos, vel = read(eds.POSITION_ACTUAL), read(eds.VELOCITY_ACTUAL)
            print(f"0x6064 {pos:>12} inc = {scaling.metres(pos):+.6f} m   0x606C {vel:>10} "
                  f"inc/s = {scaling.metres(vel):+.6f} m/s", flush=True)
            time.sleep(args.every)
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        print(f"python -m controller probe: error: no SDO answer from node {args.node_id}: "
              f"{exc} (is it in NMT STOPPED, or is the node id wrong?)", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        pass
    finally:
        network.disconnect()
    return 0
