"""``friction-hil baselines --out DIR`` (``make baselines``): the thesis' chapter 2 PID
baselines (figures 2-7, 2-8, 2-9) offline."""

from __future__ import annotations

import argparse

from controller.cli.errors import EXIT_CODES_HELP, EXIT_OK, CliError, require_extra

HELP = "the thesis' chapter 2 PID baselines offline (figures 2-7 to 2-9)"


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("baselines", help=HELP, description=__doc__, epilog=EXIT_CODES_HELP)
    p.add_argument("--out", default="out/baselines", metavar="DIR",
                   help="output directory (default: out/baselines)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="control rate [Hz] (default: 1000)")
    p.set_defaults(func=cmd_baselines)


def cmd_baselines(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise CliError(f"--rate must be > 0, got {args.rate!r}")
    require_extra("plot", "trace.png")  # before the first run writes anything
    from controller.analysis.baselines import run_baselines

    run_baselines(args.out, args.rate)
    return EXIT_OK
