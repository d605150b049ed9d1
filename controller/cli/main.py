"""The ``friction-hil`` command line.

Each subcommand is one module of this package with ``add_subparser(subparsers)``, which
adds its parser and sets ``func`` to a ``cmd_<name>(args) -> int`` handler; list the
module in COMMANDS. Handlers raise `CliError` for bad input: `main` prints it as one line
on stderr, exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from controller.cli import compare, hil, identify, montecarlo, pe, reproduce, simulate, sweep
from controller.cli.errors import EXIT_CODES_HELP, EXIT_USAGE, PROG, CliError, version

#: Subcommand modules, in help order.
COMMANDS = (simulate, compare, reproduce, sweep, montecarlo, pe, hil, identify)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Adaptive friction compensation (Misovec 1997) and CAN HIL.",
        epilog=EXIT_CODES_HELP)
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS:
        module.add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``friction-hil`` console script; returns the exit code."""
    parser = build_parser()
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
