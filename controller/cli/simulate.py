"""``friction-hil simulate``: one task offline (controller and plant in one process)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from controller.cli.args import check_out_dir
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args
from controller.runtime.records import json_text

if TYPE_CHECKING:
    from controller.bench.summary import RunSummary


def format_summary(s: RunSummary) -> str:
    """Short human-readable report of a summary."""
    m = s.metrics
    pe = " with p.e." if s.pe else ""
    pe += " (fixed point)" if s.arith == "fixed" else ""
    return (
        f"{s.task} / {s.controller}{pe} ({s.variant} plant): "
        f"{m.duration_s:g} s at {s.rate_hz:g} Hz, {s.n_steps} steps "
        f"in {s.wall_time_s:.2f} s\n"
        f"second half: max |e| {100 * m.max_abs_error_m:.3f} cm, "
        f"rms {100 * m.rms_error_m:.3f} cm, stick {100 * m.stick_fraction:.1f} %, "
        f"max |u| {m.max_abs_force_n:.3f} N (peak {m.peak_force_n:.3f} N)"
    )


def cmd_simulate(args: argparse.Namespace) -> int:
    from controller.analysis.outputs import OUTPUT_FILES, write_outputs
    from controller.bench.scenario import run_scenario

    scenario = scenario_from_args(args)
    check_out_dir(args.out, OUTPUT_FILES)
    bar = progress_for(args, f"{scenario.task}/{scenario.controller} ")
    try:
        trace, summary = run_scenario(scenario, progress=bar)
    except ValueError as exc:  # e.g. a trace that would not fit in memory
        raise CliError(str(exc)) from None
    paths = write_outputs(trace, summary, args.out) if args.out else {}
    if args.json:
        print(json_text(summary, indent=None))
    else:
        print(format_summary(summary))
        if paths:
            print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="offline closed loop: controller + plant emulator",
                       description="Run one task offline (controller and plant in one "
                                   "process) and report tracking metrics.")
    add_scenario_arguments(p)
    p.add_argument("--out", metavar="DIR", help="write trace.csv, trace.png, summary.json")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (the summary) on stdout")
    add_progress_argument(p)
    p.set_defaults(func=cmd_simulate)
