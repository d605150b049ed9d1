"""``python -m plant_emulator``: the drive emulator node on a CAN bus (see `node`).

    python -m plant_emulator --interface socketcan --channel vcan0 --mode realtime \\
        --rate 1000 --duration 10 [--set plant.NAME=VALUE] [--variant NAME] \\
        [--cmd-timeout-cycles 10] [--log record.csv] [--summary drive.json]

Exit code 0 after the run (also when stopped by SIGTERM / SIGINT; the record is still
written), 2 for bad arguments or a bus that cannot be opened. SIGUSR1 re-arms after a
safe torque off.
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import sys
from pathlib import Path

from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.runtime.overrides import OverrideError, apply_overrides
from controller.runtime.process import run_node
from plant_emulator.node import DriveConfig, DriveNode
from plant_emulator.params import VARIANTS, variant


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"friction-hil {version('friction-hil')} (plant emulator)"
    except PackageNotFoundError:
        return "friction-hil plant emulator (not installed)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m plant_emulator",
                                description="Plant emulator (servo drive) CAN node.",
                                epilog="exit codes: 0 ran, no fault; 1 ran but went to safe "
                                       "torque off; 2 could not run (bad input, no bus)")
    p.add_argument("--version", action="version", version=_version())
    add_bus_arguments(p)
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime: keep the tick schedule, hold the last command on a miss; "
                        "lockstep: wait for each tick's command (deterministic)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ", help="tick rate")
    p.add_argument("--duration", type=float, required=True, metavar="S", help="run time [s]")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="plant.NAME=VALUE", help="override a PlantParams field")
    p.add_argument("--variant", default="nominal", choices=list(VARIANTS))
    p.add_argument("--cmd-timeout-cycles", type=int, default=10, metavar="CYCLES",
                   help="cycles without a valid FORCE_CMD before safe torque off (default 10)")
    p.add_argument("--spin-us", type=float, default=200.0,
                   help="poll instead of sleeping this long before each tick (0: sleep)")
    p.add_argument("--lockstep-timeout", type=float, default=5.0, metavar="S",
                   help="lockstep: wait this long for a command before counting a miss")
    p.add_argument("--start-delay", type=float, default=0.05, metavar="S",
                   help="real time: delay from start to tick 0")
    p.add_argument("--log", type=Path, metavar="FILE", help="per-tick record (CSV)")
    p.add_argument("--summary", type=Path, metavar="FILE", help="run summary (JSON)")
    p.add_argument("--ready", type=Path, metavar="FILE",
                   help="create FILE once the bus is open (for a harness)")
    p.add_argument("--cpu", type=int, action="append", metavar="CPU",
                     help="pin to this CPU (repeatable)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (root)")
    return p


def main(argv: list[str] | None = None) -> int:
    faulthandler.enable()  # a hung drive dumps its threads' stacks on SIGABRT (the harness)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        targets = apply_overrides({"plant": variant(args.variant)}, args.overrides)
        cfg = DriveConfig(args.rate, args.duration, targets["plant"], args.mode,
                          args.cmd_timeout_cycles, args.spin_us, args.lockstep_timeout,
                          args.start_delay)
    except (OverrideError, ValueError) as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    node = DriveNode(bus, cfg)

    def rearm() -> None:
        node.drive.rearm_requested = True

    return run_node(node, bus, rearm, args.ready, args.log, args.summary, args.cpu,
                    args.rt_priority)


if __name__ == "__main__":
    sys.exit(main())
