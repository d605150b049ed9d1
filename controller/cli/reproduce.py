"""``friction-hil reproduce``: the thesis' results table, written to DIR/report.md."""

from __future__ import annotations

import argparse
import time

from controller.cli.args import check_out_dir
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for


def cmd_reproduce(args: argparse.Namespace) -> int:
    from controller.analysis.reproduce import CASES, run_all, write_report

    cases = tuple(c for c in CASES if not args.only or c.key in args.only)
    unknown = sorted(set(args.only or ()) - {c.key for c in CASES})
    if unknown:
        raise CliError(f"--only: unknown case(s) {', '.join(unknown)}; known: "
                       f"{', '.join(c.key for c in CASES)}")
    check_out_dir(args.out, ("report.md", *(f"{c.key}.png" for c in cases)))
    start = time.perf_counter()
    outcomes = run_all(cases, args.out, args.workers,
                       progress_for(args, f"reproduce {len(cases)} cases "))
    wall = time.perf_counter() - start
    report = write_report(outcomes, args.out, wall)
    width = max(len(o.case.key) for o in outcomes)
    for o in outcomes:
        print(f"{o.case.key:<{width}}  {o.case.figure:<18} {o.verdict}")
    print(f"{len(outcomes)} cases in {wall:.0f} s; report: {report}")
    return 1 if any(o.verdict == "UNEXPECTED" for o in outcomes) else 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="run the thesis' results table, write report.md",
                       description="Run every case of the thesis' results (chapters 2, 3, "
                                   "5) and write DIR/report.md with thesis vs ours and plots. "
                                   "Exit 1 if a claim behaves other than documented.")
    p.add_argument("--out", default="out/reproduce", metavar="DIR")
    p.add_argument("--only", nargs="*", metavar="CASE", help="run only these cases")
    p.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    add_progress_argument(p)
    p.set_defaults(func=cmd_reproduce)
