"""The ``friction-hil`` command line.

Each subcommand is one module of this package with ``add_subparser(subparsers)``, which
adds its parser and sets ``func`` to a ``cmd_<name>(args) -> int`` handler; list it in
COMMANDS with its one-line help. Only the module of the subcommand given is imported
(``friction-hil --help`` imports none: it lists COMMANDS), so a command loads only what
it needs. Handlers raise `CliError` for bad input: `main` prints it as one line on
stderr, exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from controller.cli.errors import EXIT_CODES_HELP, EXIT_USAGE, PROG, CliError, version

#: Subcommand -> its one-line help (the module's add_parser help; a test keeps them
#: equal), in help order; module controller.cli.<name>, imported on use only.
COMMANDS = {
    "simulate": "offline closed loop: controller + plant emulator",
    "compare": "float reference vs fixed-point (or C) step",
    "reproduce": "run the thesis' results table, write report.md",
    "sweep": "adaptive compensator over gamma x p.e. amplitude",
    "montecarlo": "Monte-Carlo study over drawn parameters",
    "pe": "p.e. level of a run (definition 3.3.1), section 4.6",
    "hil": "HIL run: plant emulator and controller as CAN nodes",
    "identify": "identify an axis (mass, friction), design its loop",
    "baselines": "the thesis' chapter 2 PID baselines offline (figures 2-7 to 2-9)",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser: every subcommand's (`only` None), or that one's in full and the others
    listed only (their modules are not imported)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Adaptive friction compensation (Misovec 1997) and CAN HIL.",
        epilog=EXIT_CODES_HELP)
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        if only is None or name == only:
            importlib.import_module(f"controller.cli.{name}").add_subparser(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``friction-hil`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMANDS else "")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse usage errors (2) and --help (0)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return args.func(args)
    except CliError as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
