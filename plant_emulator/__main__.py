"""``python -m plant_emulator``: the drive emulator node on a CAN bus, in one of two drive
profiles (``--drive``):

- ``friction-hil`` (default): this project's own DBC frames (see `plant_emulator.drives.own`)::

    python -m plant_emulator --interface socketcan --channel vcan0 --mode realtime \\
        --rate 1000 --duration 10 [--set plant.NAME=VALUE] [--variant NAME] \\
        [--cmd-timeout-cycles 10] [--log record.csv] [--summary drive.json]

- ``cia402``: a CANopen CiA 402 servo drive in cyclic synchronous torque, paced by the
  master's SYNC (see `plant_emulator.drives.cia402`)::

    python -m plant_emulator --drive cia402 --node-id 5 --interface socketcan \\
        --channel can0 [--eds FILE] [--mode realtime|lockstep] [--duration S] \\
        [--idle-exit S] [--exit-on-session-end] [--log record.csv] [--summary drive.json]

``--config-json FILE``: the options as one strict JSON document (what the HIL harness
writes, `controller.runtime.node_options`). Options of one profile given to the other
are refused (`plant_emulator.drives`: the profiles, each set up by its module, and the
options only it takes). Exit code 0 after the run (also when stopped by SIGTERM /
SIGINT; the record is still written), 1 if it ran but went to safe torque off
(friction-hil) or ran a fault reaction (cia402), 2 for bad arguments or a bus that
cannot be opened. SIGUSR1 re-arms after a safe torque off
(friction-hil) or acts as the drive's fault reset input (cia402).
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import sys
from pathlib import Path

from controller.bus.options import add_bus_arguments, bus_from_args
from controller.bus.transport import TransportError
from controller.runtime.node_options import add_config_json_argument
from controller.runtime.overrides import OverrideError, apply_overrides
from controller.runtime.process import run_node
from controller.runtime.realtime import DEFAULT_PRIORITY, parse_priority
from controller.runtime.records import OutputError
from controller.runtime.timing import LOCKSTEP_WINDOW_S
from plant_emulator.drives import DEFAULT_PROFILE, ONLY_OPTIONS, PROFILES, emulator_profile
from plant_emulator.plant.params import VARIANTS, PlantParams, variant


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
                                       "torque off (friction-hil) or ran a fault reaction "
                                       "(cia402); 2 could not run (bad input, no bus)")
    p.add_argument("--version", action="version", version=_version())
    p.add_argument("--drive", choices=tuple(PROFILES), default=DEFAULT_PROFILE,
                   help="drive profile: friction-hil (this project's DBC frames, default) or "
                        "cia402 (CANopen CiA 402, cyclic synchronous torque)")
    add_config_json_argument(p)
    add_bus_arguments(p)
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime: keep the tick schedule, hold the last command on a miss; "
                        "lockstep: wait for each tick's command (deterministic); cia402: "
                        "the master's SYNC paces both, lockstep only widens the SYNC loss "
                        "window to --lockstep-timeout")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="tick rate (friction-hil; default 1000)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="run time [s] (friction-hil: required; cia402: record at most this "
                        "long, default the whole session)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="plant.NAME=VALUE", help="override a PlantParams field")
    p.add_argument("--variant", default="nominal", choices=list(VARIANTS))
    p.add_argument("--x0", type=float, default=0.0, metavar="METRE",
                   help="where the axis stands when the drive starts [m] (default 0)")
    p.add_argument("--cmd-timeout-cycles", type=int, metavar="CYCLES",
                   help="cycles without a valid FORCE_CMD before safe torque off "
                        "(friction-hil; default 10)")
    p.add_argument("--spin-us", type=float,
                   help="poll instead of sleeping this long before each tick (0: sleep; "
                        "friction-hil; default 200)")
    p.add_argument("--lockstep-timeout", type=float, default=LOCKSTEP_WINDOW_S, metavar="S",
                   help="lockstep: wait this long for a command before counting a miss "
                        "(cia402: for a SYNC before the SYNC loss fault, and the quiet "
                        "time that ends a complete record); default %(default)g s")
    p.add_argument("--start-delay", type=float, metavar="S",
                   help="real time: delay from start to tick 0 (friction-hil; default 0.05)")
    p.add_argument("--node-id", type=int, metavar="ID",
                   help="CANopen node id 1..127 (cia402; required)")
    p.add_argument("--eds", type=Path, metavar="FILE",
                   help="the drive's EDS (cia402; default this project's "
                        "friction_hil_cia402.eds)")
    p.add_argument("--idle-exit", type=float, metavar="S",
                   help="exit after this long without any frame (cia402; default 30)")
    p.add_argument("--exit-on-session-end", action="store_true", default=None,
                   help="exit when the master ends the session (NMT pre-operational, stop "
                        "or reset after OPERATION ENABLED; cia402; the HIL harness's "
                        "option). Default: stay on the bus like a real drive until "
                        "--idle-exit")
    p.add_argument("--log", type=Path, metavar="FILE", help="per-tick record (CSV)")
    p.add_argument("--summary", type=Path, metavar="FILE", help="run summary (JSON)")
    p.add_argument("--ready", type=Path, metavar="FILE",
                   help="create FILE once the bus is open (for a harness)")
    p.add_argument("--cpu", type=int, action="append", metavar="CPU",
                     help="pin to this CPU (repeatable)")
    p.add_argument("--rt-priority", default="auto", metavar="auto|P",
                   help=f"auto (default): SCHED_FIFO {DEFAULT_PRIORITY} and locked memory "
                        "where this user may, in real time (lockstep: normal scheduling), "
                        "else one line says why not; P: SCHED_FIFO P; 0: normal scheduling")
    return p


def _refuse(args: argparse.Namespace) -> None:
    """ValueError naming the options of other profiles that were given."""
    for profile, flags in ONLY_OPTIONS.items():
        given = [flag for dest, flag in flags.items()
                 if profile != args.drive and getattr(args, dest) is not None]
        if given:
            raise ValueError(f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} "
                             f"not apply to --drive {args.drive}")


def main(argv: list[str] | None = None) -> int:
    faulthandler.enable()  # a hung drive dumps its threads' stacks on SIGABRT (the harness)
    p = build_parser()
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    profile = emulator_profile(args.drive)

    def plant() -> PlantParams:
        return apply_overrides({"plant": variant(args.variant)}, args.overrides)["plant"]

    try:
        _refuse(args)
        cfg = profile.config(args, plant, p.error)
        rt_priority = parse_priority(args.rt_priority)
        make_node = profile.node(cfg)
    except (OverrideError, ValueError) as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    node = make_node(bus)

    def rearm() -> None:
        node.drive.rearm_requested = True

    try:
        return run_node(node, bus, rearm, args.ready, args.log, args.summary, args.cpu,
                        rt_priority, args.mode == "lockstep", "drive")
    except OutputError as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
