"""``friction-hil identify``: commission an axis against the plant library:
the identification experiments (`controller.law.experiments`) offline through the wire
model of a drive profile, or through the HIL against the emulated drive; then the fit
(eq. 2.4), the loop designed for the axis, and the report.

Exit codes: 0 identified (pre-sliding may be skipped for a coarse encoder: said); 1 ran,
but a fault stopped it or a stage could not identify its parameters (no breakaway, no
steady speeds; the report says which, the data so far kept); 2 nothing moved (bad input,
a plan that does not fit the window, no bus).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from controller.cli.args import apply_set, check_out_dir
from controller.cli.errors import EXIT_FAULTED, EXIT_OK, PROG, CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.drives.base import ALIASES, DEFAULT_PROFILE, PROFILES
from controller.law.experiments import IdentifySettings, Plan, PlanError, Window
from plant_emulator.plant.params import PlantParams

MODES = ("offline", "lockstep", "realtime")
EXIT_HELP = ("exit codes: 0 identified (pre-sliding may be skipped for a coarse encoder); "
             "1 ran, but a fault stopped it or a stage identified nothing (no breakaway, "
             "no steady speed): the report says which; 2 nothing moved (bad input, a plan "
             "that does not fit the window, no bus)")


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify an axis (mass, friction), design its loop",
                       description="Run the identification experiments (breakaway ramps, "
                                   "Stribeck velocity holds, mass sines, pre-sliding) "
                                   "inside the safety window, fit eq. 2.4, design the loop "
                                   "and write identify.md / .json / .toml.",
                       epilog=EXIT_HELP)
    p.add_argument("--config", metavar="AXIS.TOML",
                   help="axis file: [safety] window, [drive] scaling, [identify] settings")
    p.add_argument("--drive", default=None, choices=[*PROFILES, *ALIASES],
                   help="drive profile whose wire the run goes through (own = "
                        "friction-hil; default friction-hil, or the file's)")
    p.add_argument("--mode", default="offline", choices=MODES,
                   help="offline (plant library, wire model), or HIL against the emulated "
                        "drive in lockstep / real time (default offline)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="loop rate (default 1000 Hz, or the file's)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="plant.NAME=VALUE|identify.NAME=VALUE",
                   help="the emulated axis (PlantParams) or an experiment setting "
                        "(IdentifySettings); repeatable")
    for flag, unit in (("--x-min", "m"), ("--x-max", "m"), ("--v-max", "m/s"),
                       ("--force-limit", "N")):
        p.add_argument(flag, type=float, default=None, metavar=unit.upper(),
                       help=f"[safety] {flag[2:].replace('-', '_')} [{unit}]")
    p.add_argument("--x-start", type=float, default=None, metavar="M",
                   help="where the axis starts [m] (default: the window's centre)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the plan (each move, its duration and extent) and stop; "
                        "a plan that does not fit the window is refused")
    p.add_argument("--out", metavar="DIR", help="write the report here")
    p.add_argument("--transport", default="auto", help="HIL: the bus (as friction-hil hil)")
    add_progress_argument(p)
    p.set_defaults(func=cmd_identify)


def settings_from(args: argparse.Namespace) -> tuple[Window, IdentifySettings, PlantParams,
                                                     str, float, dict[str, object]]:
    """(window, settings, true plant, profile, rate, file values) from file and flags."""
    file: dict[str, object] = {}
    if args.config:
        from controller.cli.axis_config import load_axis_config

        file = load_axis_config(args.config)
    w0 = Window()

    def pick(flag: str, key: str, default: float) -> float:
        value = getattr(args, flag)
        return float(value if value is not None else file.get(key, default))  # type: ignore[arg-type]

    try:
        window = Window(pick("x_min", "x_min", w0.x_min), pick("x_max", "x_max", w0.x_max),
                        pick("v_max", "v_max", w0.v_max),
                        pick("force_limit", "force_limit", w0.force_limit))
    except ValueError as exc:
        raise CliError(f"[safety]: {exc}") from None
    name = args.drive or str(file.get("drive", DEFAULT_PROFILE))
    profile = ALIASES.get(name, name)
    if profile not in PROFILES:
        raise CliError(f"--drive {name!r}: expected {', '.join(PROFILES)} (or "
                       f"{', '.join(f'{a} for {n}' for a, n in ALIASES.items())})")
    rate = float(args.rate if args.rate is not None else file.get("rate", 1000.0))  # type: ignore[arg-type]
    if not 10.0 <= rate <= 10_000.0:
        raise CliError(f"--rate {rate:g} Hz: identify runs at 10 Hz .. 10 kHz")
    items = [*file.get("plant", []), *file.get("identify", []),  # type: ignore[misc]
             *args.overrides]
    targets, _ = apply_set({"plant": PlantParams(), "identify": IdentifySettings()}, items)
    return (window, targets["identify"], targets["plant"], profile, rate,  # type: ignore[return-value]
            file)


def make_plan(window: Window, settings: IdentifySettings, rate: float,
              x_start: float | None) -> Plan:
    from controller.law.experiments import plan_experiments

    try:
        return plan_experiments(window, settings, 1.0 / rate, x_start)
    except PlanError as exc:
        raise CliError(f"nothing moved: {exc}") from None


def cmd_identify(args: argparse.Namespace) -> int:
    window, settings, plant, profile, rate, file = settings_from(args)
    plan = make_plan(window, settings, rate, args.x_start)
    if args.dry_run:
        print("\n".join(plan.describe()))
        print("the plan fits the window (nothing moved: --dry-run)")
        return EXIT_OK
    if not args.out:
        raise CliError("--out DIR is required (or --dry-run)")
    from controller.analysis.identify_report import FILES

    check_out_dir(args.out, FILES)
    scaling = _scaling(file, profile)
    run = " ".join([PROG, *sys.argv[1:]]) if sys.argv[0].endswith(PROG) else \
        f"{PROG} identify (as called)"
    bar = progress_for(args, "identify ")
    print(f"identify: {len(plan.segments)} moves, {plan.duration:.1f} s ({args.mode}, "
          f"{profile})", file=sys.stderr)
    if args.mode == "offline":
        from controller.bench.identify_run import run_identification

        trace, _, info = run_identification(plan, plant, profile, scaling, args.x_start,
                                            progress=bar)
        cols = trace.columns
        delay, encoder, fault = info.delay, info.encoder, None
    else:
        from controller.bench.identify_hil import IdentifyHilError, run_identify_hil

        try:
            cols, delay, encoder, fault = run_identify_hil(
                plan, plant, profile, args.mode, Path(args.out), args.transport,
                args.x_start)
        except IdentifyHilError as exc:
            raise CliError(str(exc)) from None
    return finish(plan, cols, delay, encoder, Path(args.out), run, plant, fault)


def _scaling(file: dict[str, object], profile: str):  # -> AxisScaling | None
    from controller.bench.profiles import profile_named

    if not profile_named(profile).axis_units:
        return None
    keys = ("encoder", "rated_torque", "force_per_torque")
    if all(k in file for k in keys):
        from controller.bus.canopen.cia402 import AxisScaling

        try:
            return AxisScaling(*(file[k] for k in keys))  # type: ignore[arg-type]
        except ValueError as exc:
            raise CliError(f"[drive] scaling: {exc}") from None
    return None


def finish(plan: Plan, cols: dict[str, np.ndarray], delay: int, encoder: float, out: Path,
           run: str, truth: PlantParams | None, fault: str | None) -> int:
    """Fit, design, report; print the summary; the exit code."""
    from controller.analysis.identify_design import design_for
    from controller.analysis.identify_fit import applied_force, identify
    from controller.analysis.identify_report import estimates, write_report

    refused = _refusal(cols, plan)
    if refused:
        print(f"{PROG} identify: error: nothing moved: {refused}", file=sys.stderr)
        return 2
    r = identify(cols, plan, delay, encoder)
    if fault:
        r.problems.insert(0, f"fault: {fault}")
    d = design_for(r) if r.stribeck is not None and r.mass is not None else None
    status = "ok" if d is not None and not fault else "partial"
    paths = write_report(out, plan, r, d, cols, applied_force(cols, delay), run, truth,
                         status)
    for name, e in estimates(r).items():
        true = f"  (true {getattr(truth, name):.5g})" if truth is not None else ""
        text = "not identified" if e is None else \
            f"{e.value:.5g} {e.unit}  95 % [{e.low:.4g}, {e.high:.4g}]"
        print(f"  {name:7s} {text}{true}")
    for p in r.problems:
        print(f"{PROG} identify: {p}", file=sys.stderr)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return EXIT_OK if status == "ok" else EXIT_FAULTED


def _refusal(cols: dict[str, np.ndarray], plan: Plan) -> str | None:
    """The program's refusal at tick 0 (the start left no room): nothing moved."""
    if "refused" in cols and len(cols["refused"]) and cols["refused"][0] > 0:
        x0 = float(cols["x_meas"][0])
        return (f"the axis is at {x0 * 1e3:+.3f} mm: {plan.fit_problem(x0)}; move it "
                "towards the window's centre")
    return None
