"""``python -m controller identify``: commission an axis on its drive: the
identification experiments as the controller node's law (`controller.law.experiments`),
with everything ``run`` has (``--config axis.toml``, both drive profiles, the limits and
faults latching exactly as in ``run``), then, with ``--out DIR``, the fit, the designed
loop and the report (`friction-hil identify`'s).

The node itself loads what ``run`` loads; the fit (scipy, matplotlib) is imported only
after the node has finished and left the drive safe. Exit codes: 0 identified; 1 ran, but
a fault stopped it or a stage identified nothing (the data so far kept and reported);
2 nothing moved (bad input, a plan that does not fit the window, no bus).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from controller.cli.errors import CliError

PROG = "python -m controller identify"


def add_subparser(sub: argparse._SubParsersAction) -> None:
    from controller.cli.run import add_run_arguments

    p = sub.add_parser("identify", help="identify the axis on its drive, design its loop",
                       description=__doc__.split("\n\n")[0])
    add_run_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="fit, design and report into DIR (controller.csv there too)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the plan and stop (a plan outside the window is refused)")
    p.set_defaults(func=cmd_identify_node)


def split_items(items: list[str]) -> tuple[list[str], list[str]]:
    """(identify.* items, the others)."""
    ident = [i for i in items if i.startswith("identify.")]
    return ident, [i for i in items if not i.startswith("identify.")]


def plan_for(limits: Any, rate_hz: float, items: list[str]) -> Any:
    """The plan inside the node's limits (the [safety] window), CliError if it does not
    fit."""
    from controller.law.experiments import IdentifySettings, PlanError, Window, plan_experiments
    from controller.runtime.overrides import OverrideError, apply_overrides

    try:
        settings = apply_overrides({"identify": IdentifySettings()}, items)["identify"]
        window = Window(limits.x_min, limits.x_max, limits.v_max, limits.force)
        return plan_experiments(window, settings, 1.0 / rate_hz)
    except OverrideError as exc:
        raise CliError(f"--set: {exc}") from None
    except PlanError as exc:
        raise CliError(f"nothing moved: {exc}") from None
    except ValueError as exc:
        raise CliError(str(exc)) from None


def cmd_identify_node(args: argparse.Namespace) -> int:
    from controller.cli.run import cmd_run, merged
    from controller.law.experiments import ExperimentLaw
    from controller.node import Limits

    if args.task is None:
        args.task = "step"  # the node's spec needs one; the experiments ignore it
    file_items: list[str] = []
    if args.config:
        from controller.cli.axis_config import load_axis_config

        file_items = list(load_axis_config(args.config).get("identify", []))
    ident, rest = split_items(args.overrides)
    args.overrides = rest
    ident = [*file_items, *ident]
    a = merged(args)
    limits = Limits(a.force_limit, a.x_min, a.x_max, a.v_max)
    plan = plan_for(limits, a.rate, ident)
    if args.dry_run:
        print("\n".join(plan.describe()))
        print("the plan fits the window (nothing moved: --dry-run)")
        return 0
    if args.out is not None:
        from controller.cli.args import check_out_dir

        check_out_dir(str(args.out), ("identify.json", "stribeck.png"))  # and its figures
        if args.log is None:
            args.log = args.out / "controller.csv"
    seen: dict[str, Any] = {}

    def make_law(lim: Any, spec: Any, scaling: Any) -> tuple[Any, int]:
        p = plan_for(lim, spec.rate_hz, ident)
        seen["scaling"], seen["plan"] = scaling, p
        print(f"identify: {len(p.segments)} moves, {p.duration:.1f} s; the node's limits "
              "latch as in run", file=sys.stderr)
        def progress(i: int, seg: Any) -> None:
            print(f"identify: move {i + 1}/{len(p.segments)}: {seg.describe(p.dt)}",
                  file=sys.stderr, flush=True)

        return ExperimentLaw(p, progress), p.ticks

    code = cmd_run(args, make_law)
    if args.out is None or "plan" not in seen:
        return code
    return report(seen["plan"], args.log, args.out, seen["scaling"], a.drive, code)


def report(plan: Any, record: Path, out: Path, scaling: Any, profile: str, code: int) -> int:
    """After the node: the fit, design and report of its record (scipy loaded here)."""
    import numpy as np

    from controller.cli.identify import finish
    from controller.runtime.records import read_float_columns

    if not record.exists():
        print(f"{PROG}: error: no record {record} (the node wrote none)", file=sys.stderr)
        return code or 1
    cols = {k: np.asarray(v, dtype=float) for k, v in read_float_columns(record).items()}
    from controller.bench.profiles import profile_named

    wire = profile_named(profile)
    delay, encoder = wire.command_delay, wire.encoder_step(scaling)
    fault = "the node latched a fault (controller record / log)" if code == 1 else None
    run = " ".join(["python -m controller", *sys.argv[1:]])
    result = finish(plan, cols, delay, encoder, out, run, None, fault)
    return max(result, code)
