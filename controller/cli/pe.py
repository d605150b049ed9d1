"""``friction-hil pe``: p.e. level of a run (definition 3.3.1) and the section 4.6 design
procedure for a baseline task."""

from __future__ import annotations

import argparse

from controller.cli.args import parse_tones
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.law.params import ControllerParams
from controller.law.reference import TASKS
from controller.runtime.records import json_text


def cmd_pe(args: argparse.Namespace) -> int:
    from controller.analysis.pe_report import design_report, pe_of_trace, read_trace_columns
    from plant_emulator.plant.params import variant

    params = ControllerParams()
    out: dict[str, object] = {}
    if args.trace:
        try:
            cols = read_trace_columns(args.trace)
            out["trace"] = pe_of_trace(cols["t"], cols["v"], args.window, args.eps0, params)
        except (OSError, ValueError) as exc:
            raise CliError(str(exc)) from None
    if args.design:
        out["section_4_6"] = design_report(args.design, parse_tones(args.pe), params,
                                           variant("nominal"),
                                           progress_for(args, "section 4.6 design "))
    if not out:
        raise CliError("give a TRACE.csv and/or --design TASK")
    if args.json:
        print(json_text(out, indent=None))
        return 0
    if "trace" in out:
        r = out["trace"]
        assert isinstance(r, dict)
        verdict = "sufficiently exciting" if r["sufficiently_exciting"] else "NOT exciting"
        print(f"p.e. level of w(v), windows of {r['window_s']:g} s ({r['windows']}): min "
              f"{r['min_level']:.3g} at t = {r['t_of_min_level_s']:.1f} s, median "
              f"{r['median_level']:.3g}, max {r['max_level']:.3g}; eps0 = {r['eps0']:g}: "
              f"{verdict}")
    if "section_4_6" in out:
        r = out["section_4_6"]
        assert isinstance(r, dict)
        print(f"section 4.6 design procedure, task {r['task']}: "
              f"{'feasible' if r['feasible'] else 'INFEASIBLE'}")
        for line in r["why_infeasible"]:  # type: ignore[attr-defined]
            print(f"  - {line}")
        for key in ("ratio_needed", "best_ratio", "eps0_required_lipschitz",
                    "eps0_required_bounded_only", "eps0_max_possible", "fpmin", "delta0_max"):
            print(f"  {key:<28} {r[key]:.4g}")
    return 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pe", help="p.e. level of a run (definition 3.3.1), section 4.6",
                       description="Smallest eigenvalue of the windowed integral of w w^T "
                                   "over sliding windows of a trace, normalised by the "
                                   "window, and whether it reaches eps0; optionally the "
                                   "section 4.6 design procedure for a baseline task (when "
                                   "infeasible, each failing condition with its numbers "
                                   "and what would satisfy it).",
                       epilog="exit codes: 0 evaluated, whatever the verdict (feasible or "
                              "not, exciting or not: the verdict is the output, and --json "
                              "has 'feasible', 'why_infeasible', 'sufficiently_exciting'); "
                              "2 could not run (bad input)")
    p.add_argument("trace", nargs="?", help="trace.csv from simulate / hil")
    p.add_argument("--window", type=float, default=1.0, metavar="S", help="delta0 [s]")
    p.add_argument("--eps0", type=float, default=1e-4,
                   help="required level (default 1e-4: a practical threshold; the "
                        "section 4.6 level is unreachable, see --design)")
    p.add_argument("--design", choices=list(TASKS), metavar="TASK",
                   help="evaluate the section 4.6 procedure for this task")
    p.add_argument("--pe", action="append", default=[], metavar="AMP@HZ",
                   help="p.e. tones of the design task")
    p.add_argument("--json", action="store_true")
    add_progress_argument(p)
    p.set_defaults(func=cmd_pe)
