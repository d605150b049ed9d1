"""``python -m controller.cli.baselines --out DIR`` (``make baselines``): the thesis'
chapter 2 PID baselines (figures 2-7, 2-8, 2-9) offline."""

from __future__ import annotations

import argparse
import sys

from controller.analysis.baselines import run_baselines
from controller.cli.errors import EXIT_USAGE, CliError, require_extra


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m controller.cli.baselines",
                                     description=__doc__)
    parser.add_argument("--out", default="out/baselines", metavar="DIR",
                        help="output directory (default: out/baselines)")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                        help="control rate [Hz] (default: 1000)")
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error(f"--rate must be > 0, got {args.rate!r}")
    try:
        require_extra("plot", "trace.png")
    except CliError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    run_baselines(args.out, args.rate)
    return 0


if __name__ == "__main__":
    sys.exit(main())
