"""``friction-hil compare``: the float reference against the fixed-point (or C) step."""

from __future__ import annotations

import argparse
import math

from controller.cli.args import check_out_dir
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.fixed.registry import ControlSpec
from controller.law.reference import TASKS, Tone
from controller.runtime.records import json_text


def format_compare(s: dict[str, object]) -> str:
    """Human-readable report of a run_compare summary."""
    from controller.analysis.compare import pe_text

    tr, sh = s["tracking"], s["shadow"]
    assert isinstance(tr, dict) and isinstance(sh, dict)
    fd = sh["force_diff"]
    lines = [
        f"{s['task']}{pe_text(tuple(Tone(**t) for t in s['pe']))}: "  # type: ignore[union-attr]
        f"{s['duration_s']:g} s, fixed step: {s['fixed_step']}",
        f"tracking rms (2nd half): float {1e3 * tr['rms_error_float_m']:.4f} mm, fixed "
        f"{1e3 * tr['rms_error_fixed_m']:.4f} mm ({100 * tr['rms_error_rel_diff']:+.3f} %), "
        f"{'within' if tr['within_tolerance'] else 'OUTSIDE'} 5 % / 0.2 mm; max |x_fixed - "
        f"x_float| {1e3 * tr['max_abs_position_diff_m']:.4f} mm",
        f"force, same inputs: max {fd['max_lsb']:.2f} LSB ({1e6 * fd['max_n']:.2f} uN), "
        f"rms {fd['rms_lsb']:.3f} LSB; budget max {sh['force_budget_max_lsb']:.1f} LSB, "
        f"{'within' if sh['force_within_budget'] else 'EXCEEDED'} "
        f"(worst |diff|/budget {sh['force_worst_ratio']:.3f})",
        "theta diff max " + ", ".join(f"{x:.2e}" for x in sh["theta_diff_max"])
        + " (budget " + ", ".join(f"{x:.2e}" for x in sh["theta_budget_max"]) + ")",
    ]
    sweep = s.get("sweep")
    if isinstance(sweep, dict):
        for kind in ("theta_frac", "vel_frac"):
            block = sweep[kind]
            lines.append(f"sweep {kind} (degrades at {block['degrades_at']}):")
            for r in block["rows"]:
                lines.append(
                    f"  {r['bits']:2d} bits: rms {1e3 * r['rms_error_m']:.4f} mm "
                    f"{'ok ' if r['tracking_ok'] else 'BAD'}  force max "
                    f"{r['force_diff_max_lsb']:9.2f} LSB rms {r['force_diff_rms_lsb']:8.3f}  "
                    f"theta {r['theta_diff_max']:.2e}  envelope {r['envelope_max_lsb']:.1f} "
                    f"{'ok' if r['within_envelope'] else 'exceeded'}, predicted "
                    f"{r['predicted_budget_max_lsb']:.1f} LSB "
                    f"{'ok' if r['within_predicted_budget'] else 'exceeded'}"
                    + (f", lost increments {100 * r['lost_increment_share']:.3g} %"
                       if "lost_increment_share" in r else ""))
    return "\n".join(lines)


def add_subparser(sub: argparse._SubParsersAction) -> None:
    """``friction-hil compare``: float reference vs fixed-point step on one task."""
    p = sub.add_parser("compare", help="float reference vs fixed-point (or C) step",
                       description="Run the float reference and the fixed-point step on "
                                   "one task, compare tracking, the per-step force error "
                                   "(against its a-priori budget) and estimates.")
    p.add_argument("--task", required=True, choices=list(TASKS), help="baseline task")
    p.add_argument("--pe", action="append", default=[], metavar="AMP@HZ[@PHASE]",
                   help="p.e. tone, e.g. 0.01@2; repeatable (at most 4)")
    p.add_argument("--duration", type=float, default=50.0, metavar="S",
                   help="simulated time [s] (default 50)")
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="control rate [Hz] (default 1000)")
    p.add_argument("--c-step", action="store_true",
                   help="run the C step (firmware_ref, built with make) instead of the "
                        "Python fixed-point model")
    p.add_argument("--sweep", action="store_true",
                   help="also run the word-length sweep (theta_hat and velocity bits)")
    p.add_argument("--sweep-duration", type=float, default=None, metavar="S",
                   help="duration of each sweep run (default: --duration)")
    p.add_argument("--out", metavar="DIR", help="write compare.png and compare.json")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_progress_argument(p)
    p.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    from controller.analysis.compare import run_compare  # scipy.signal: on use only

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise CliError(f"--duration must be a finite number > 0, got {args.duration!r}")
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f"--rate must be a finite number > 0 Hz, got {args.rate!r}")
    check_out_dir(args.out, ("compare.png", "compare.json"))
    try:
        tones = tuple(Tone.parse(t) for t in args.pe)
        ControlSpec(args.task, "adaptive", args.rate, tones, arith="fixed")  # validates
        summary = run_compare(args.task, tones, args.duration, dt=1.0 / args.rate,
                              c_step=args.c_step, out_dir=args.out, sweep=args.sweep,
                              sweep_duration=args.sweep_duration,
                              progress=progress_for(args, "word-length sweep ")
                              if args.sweep else None)
    except (ValueError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    print(json_text(summary, indent=None) if args.json else format_compare(summary))
    return 0


