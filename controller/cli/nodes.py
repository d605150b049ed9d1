"""``python -m controller run|log|inject|sentinel|probe|identify``: the node processes (of
a HIL run, or on a real drive), and a look at a CiA 402 drive (the user's commands are
``friction-hil``'s, `controller.cli.main`).

    python -m controller run --interface socketcan --channel can0 --task step \\
        --controller static --duration 60 [--bus-config can.ini] [--set controller.NAME=VALUE] \\
        [--stale-cycles 10] [--force-limit 100] [--x-min -3 --x-max 3 --v-max 2] \\
        [--log cycles.csv] [--summary controller.json]

``run`` is the controller node (`controller.node`): it exits 0 after answering the last tick
of --duration (or on SIGTERM / SIGINT, or after --idle-exit seconds without a frame);
SIGUSR1 re-arms a latched fault. ``log --out frames.blf`` logs every frame on the bus until
SIGTERM, then until the bus has been quiet for --drain seconds. ``inject`` and
``sentinel`` are the harness' fault injector and stall sentinel; ``probe`` reads a CiA
402 drive's position by SDO without moving it; ``identify`` is the controller node with
the identification experiments as its law. Each subcommand imports only what it needs:
``run`` loads neither the plant emulator nor scipy nor matplotlib.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import logging
import sys

PROG = "python -m controller"

#: Subcommand -> module of this package with add_subparser(sub); imported on use only.
SUBCOMMANDS = {"run": "run", "log": "log", "inject": "inject",
               "sentinel": "sentinel", "probe": "probe", "identify": "identify_node"}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `only`, just that subcommand (keeps the other imports away)."""
    from controller.cli.errors import EXIT_CODES_HELP, version

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                     epilog=EXIT_CODES_HELP)
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in SUBCOMMANDS.items():
        if only is None or name == only:
            importlib.import_module(f"controller.cli.{module}").add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    faulthandler.enable()  # a hung node dumps its threads' stacks on SIGABRT (the harness)
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("canopen").setLevel(logging.WARNING)  # its INFO: a line per PDO map
    only = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    args = build_parser(only).parse_args(argv)
    from controller.cli.errors import CliError

    try:
        return args.func(args)
    except CliError as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return 2
