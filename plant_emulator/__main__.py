"""``python -m plant_emulator``: the drive emulator node on a CAN bus, in one of two drive
profiles (``--drive``):

- ``friction-hil`` (default): this project's own DBC frames (see `node`)::

    python -m plant_emulator --interface socketcan --channel vcan0 --mode realtime \\
        --rate 1000 --duration 10 [--set plant.NAME=VALUE] [--variant NAME] \\
        [--cmd-timeout-cycles 10] [--log record.csv] [--summary drive.json]

- ``cia402``: a CANopen CiA 402 servo drive in cyclic synchronous torque, paced by the
  master's SYNC (see `cia402_drive`, `cia402_node`)::

    python -m plant_emulator --drive cia402 --node-id 5 --interface socketcan \\
        --channel can0 [--eds FILE] [--mode realtime|lockstep] [--duration S] \\
        [--idle-exit S] [--exit-on-session-end] [--log record.csv] [--summary drive.json]

Options of one profile given to the other are refused. Exit code 0 after the run (also
when stopped by SIGTERM / SIGINT; the record is still written), 1 if it ran but went to
safe torque off (friction-hil) or ran a fault reaction (cia402), 2 for bad arguments or a
bus that cannot be opened. SIGUSR1 re-arms after a safe torque off (friction-hil) or acts
as the drive's fault reset input (cia402).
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
from controller.runtime.realtime import DEFAULT_PRIORITY, parse_priority
from controller.runtime.records import OutputError
from controller.runtime.timing import LOCKSTEP_WINDOW_S
from plant_emulator.drives.own import DriveConfig, DriveNode
from plant_emulator.plant.params import VARIANTS, variant

#: Options of one profile only (dest -> flag), with today's defaults of friction-hil.
FRICTION_HIL_ONLY = {"rate": ("--rate", 1000.0), "cmd_timeout_cycles":
                     ("--cmd-timeout-cycles", 10), "spin_us": ("--spin-us", 200.0),
                     "start_delay": ("--start-delay", 0.05)}
CIA402_ONLY = {"node_id": "--node-id", "eds": "--eds", "idle_exit": "--idle-exit",
               "exit_on_session_end": "--exit-on-session-end"}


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
    p.add_argument("--drive", choices=("friction-hil", "cia402"), default="friction-hil",
                   help="drive profile: friction-hil (this project's DBC frames, default) or "
                        "cia402 (CANopen CiA 402, cyclic synchronous torque)")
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


def _refuse(args: argparse.Namespace, flags: dict[str, str], profile: str) -> None:
    given = [flag for dest, flag in flags.items() if getattr(args, dest) is not None]
    if given:
        raise ValueError(f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not "
                         f"apply to --drive {profile}")


def _friction_hil(args: argparse.Namespace, p: argparse.ArgumentParser):  # -> node
    _refuse(args, CIA402_ONLY, "friction-hil")
    if args.duration is None:
        p.error("the following arguments are required: --duration")
    for dest, (_flag, default) in FRICTION_HIL_ONLY.items():
        if getattr(args, dest) is None:
            setattr(args, dest, default)
    targets = apply_overrides({"plant": variant(args.variant)}, args.overrides)
    return DriveConfig(args.rate, args.duration, targets["plant"], args.mode,
                       args.cmd_timeout_cycles, args.spin_us, args.lockstep_timeout,
                       args.start_delay, args.x0)


def _cia402(args: argparse.Namespace):  # -> Cia402Config
    from plant_emulator.drives.cia402.device import Cia402Config

    _refuse(args, {dest: flag for dest, (flag, _d) in FRICTION_HIL_ONLY.items()}, "cia402")
    if args.node_id is None:
        raise ValueError("--drive cia402 needs --node-id (1..127)")
    if args.eds is not None and not args.eds.is_file():
        raise ValueError(f"EDS file {args.eds} not found")
    targets = apply_overrides({"plant": variant(args.variant)}, args.overrides)
    return Cia402Config(args.node_id, args.eds, targets["plant"], args.mode, args.duration,
                        args.lockstep_timeout, 30.0 if args.idle_exit is None
                        else args.idle_exit, session_exit=bool(args.exit_on_session_end),
                        x0=args.x0)


def main(argv: list[str] | None = None) -> int:
    faulthandler.enable()  # a hung drive dumps its threads' stacks on SIGABRT (the harness)
    p = build_parser()
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        cfg = _friction_hil(args, p) if args.drive == "friction-hil" else _cia402(args)
        rt_priority = parse_priority(args.rt_priority)
    except (OverrideError, ValueError) as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    if args.drive == "cia402":
        logging.getLogger("canopen").setLevel(logging.WARNING)  # its per-SDO info lines
        try:
            from plant_emulator.drives.cia402.node import Cia402Node

            od = _load_eds(cfg)
        except ValueError as exc:
            print(f"plant_emulator: error: {exc}", file=sys.stderr)
            return 2
    try:
        bus = bus_from_args(args)
    except TransportError as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2
    if args.drive == "cia402":
        node = Cia402Node(bus, cfg, od)

        def rearm() -> None:
            node.drive.rearm_requested = True
    else:
        node = DriveNode(bus, cfg)

        def rearm() -> None:
            node.drive.rearm_requested = True

    try:
        return run_node(node, bus, rearm, args.ready, args.log, args.summary, args.cpu,
                        rt_priority, args.mode == "lockstep", "drive")
    except OutputError as exc:
        print(f"plant_emulator: error: {exc}", file=sys.stderr)
        return 2


def _load_eds(cfg):  # -> canopen.ObjectDictionary
    """The EDS parsed, with the objects the emulated drive needs (ValueError if not)."""
    from controller.bus.canopen import eds

    try:
        od = eds.load_od(cfg.eds, cfg.node_id)
    except Exception as exc:  # canopen raises many kinds on a broken file
        raise ValueError(f"cannot read EDS {cfg.eds or eds.eds_path()}: {exc}") from exc
    needed = (eds.CONTROLWORD, eds.STATUSWORD, eds.TARGET_TORQUE, eds.MODES,
              eds.INTERPOLATION_PERIOD, eds.CYCLE_PERIOD, eds.SYNC_COB_ID, eds.EMCY_COB_ID,
              eds.HEARTBEAT_CONSUMER, eds.HEARTBEAT_PRODUCER, eds.INCREMENTS_PER_M,
              eds.FORCE_PER_TORQUE, eds.RATED_TORQUE, eds.MAX_TORQUE,
              eds.QUICK_STOP_OPTION, eds.FAULT_REACTION_OPTION,
              eds.QUICK_STOP_DECELERATION, eds.RPDO_TIMEOUT_PERIODS, eds.SYNC_LOSS_PERIODS,
              eds.STANDSTILL_WINDOW, eds.SYNC_OVERFLOW, eds.RPDO_COM, eds.TPDO_COM)
    missing = [f"0x{i:04X}" for i in needed if i not in od]
    if missing:
        raise ValueError(f"EDS {cfg.eds or eds.eds_path()} lacks objects the emulated drive "
                         f"needs: {', '.join(missing)}")
    return od


if __name__ == "__main__":
    sys.exit(main())
