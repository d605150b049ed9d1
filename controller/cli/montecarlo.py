"""``friction-hil montecarlo``: one scenario over drawn plant / controller parameters."""

from __future__ import annotations

import argparse
import sys

from controller.cli.args import check_out_dir
from controller.cli.cluster_args import (
    add_cluster_arguments,
    check_cluster_arguments,
    cluster_from_args,
)
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args

DEFAULT_DURATION = 50.0


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from controller.analysis.montecarlo import (
        DEFAULT_CHUNK,
        OUTPUT_FILES,
        PLOTTED,
        StudyError,
        check_varies,
        draw_samples,
        parse_vary,
        run_study,
        sample_scenarios,
        write_study,
    )
    from controller.bench.chunks import one_by_one_note

    base = scenario_from_args(args)
    check_cluster_arguments(args)
    if args.worst < 1:
        raise CliError(f"--worst must be >= 1, got {args.worst}")
    try:  # every sample drawn and checked before anything runs
        varies = [parse_vary(text) for text in args.vary]
        check_varies(varies)
        scenarios = sample_scenarios(base, draw_samples(varies, args.samples, args.seed))
    except StudyError as exc:
        raise CliError(str(exc)) from None
    check_out_dir(args.out, OUTPUT_FILES)
    note = one_by_one_note(scenarios[:1])
    if note is not None:  # every sample shares the base's controller and arithmetic
        print(f"note: {note.replace('1 of 1 scenario(s)', 'every sample')}", file=sys.stderr)
    cluster = cluster_from_args(args)
    try:
        study = run_study(base, varies, args.samples, args.seed, args.workers,
                          args.chunk or DEFAULT_CHUNK, cluster,
                          progress_for(args, "montecarlo ", args.samples, "samples"),
                          scenarios=scenarios)
    finally:
        if cluster is not None:
            cluster.close()
    paths = write_study(study, args.out, args.worst)
    pct = study.percentiles()
    print(f"{study.samples} samples of {base.task}/{base.controller} ({base.variant} plant, "
          f"{base.duration:g} s) in {study.wall_time_s:.1f} s on {study.where} "
          f"({study.samples / study.wall_time_s:.1f} samples/s)")
    print(f"{'figure':<17} {'p5':>12} {'p50':>12} {'p95':>12} {'max':>12}")
    for name, _, scale in PLOTTED:
        if name in pct:
            p = pct[name]
            shown = f"{name.removesuffix('_m')} [cm]" if scale == 100.0 else name
            print(f"{shown:<17} " + " ".join(f"{scale * p[k]:12.7g}" for k in
                                                   ("p5", "p50", "p95", "p100")))
    failed = study.samples - len(study.values("rms_error_m"))
    if failed:
        print(f"{failed} sample(s) failed (plant diverged): see summary.json")
    worst = study.worst(1)["rms_error_m"]
    if worst:
        print(f"worst rms error: sample {worst[0]['sample']}, re-run one by one with:\n  "
              f"{worst[0]['command']}")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("montecarlo", help="Monte-Carlo study over drawn parameters",
                       description="Run one scenario for --samples draws of the --vary "
                                   "parameters (batched, here or on a Dask cluster); write "
                                   "samples.csv (values drawn, figures, the simulate "
                                   "command of each), distributions.png and summary.json "
                                   "(percentiles, worst samples).")
    add_scenario_arguments(p, duration=DEFAULT_DURATION)
    p.add_argument("--samples", type=int, default=1000, help="samples (default 1000)")
    p.add_argument("--vary", action="append", default=[], metavar="SCOPE.NAME=DIST:ARGS",
                   help="a drawn parameter, e.g. plant.v0=normal:1e-3:1e-4; DIST is "
                        "normal:MEAN:SD, uniform:LOW:HIGH, lognormal:MEDIAN:SIGMA or "
                        "choice:A:B:...; repeatable")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument("--worst", type=int, default=5,
                   help="worst samples listed per figure in summary.json (default 5)")
    p.add_argument("--out", default="out/montecarlo", metavar="DIR")
    add_cluster_arguments(p)
    add_progress_argument(p)
    p.set_defaults(func=cmd_montecarlo)
