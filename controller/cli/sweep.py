"""``friction-hil sweep``: the adaptive compensator over adaptation gain x p.e. amplitude."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from controller.cli.args import check_out_dir, float_list
from controller.cli.cluster_args import (
    add_cluster_arguments,
    check_cluster_arguments,
    cluster_from_args,
)
from controller.cli.errors import CliError
from controller.cli.progress import add_progress_argument, progress_for
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args


def check_sweep_arguments(args: argparse.Namespace) -> None:
    """The grid sets the controller, its gamma and the p.e.: refuse flags it would ignore."""
    if args.controller != "adaptive":
        raise CliError(f"--controller {args.controller}: the sweep runs the adaptive "
                       "compensator over its gain gamma; leave --controller out")
    if args.pe:
        raise CliError(f"--pe {args.pe[0]}: the sweep's p.e. is one tone per grid point, "
                       "--pe-amplitude A1,A2,... at --pe-hz F; use those")
    gamma_set = [o for o in args.overrides if o.split("=")[0].strip() == "controller.gamma"]
    if gamma_set:
        raise CliError(f"--set {gamma_set[0]}: the sweep's gains are --gamma G1,G2,...")
    if not (math.isfinite(args.pe_hz) and args.pe_hz > 0):
        raise CliError(f"--pe-hz must be a finite number > 0 Hz, got {args.pe_hz!r}")


def cmd_sweep(args: argparse.Namespace) -> int:
    from controller.analysis.sweep import run_sweep, write_sweep

    check_sweep_arguments(args)
    scenario = scenario_from_args(args)
    check_cluster_arguments(args)
    check_out_dir(args.out, ("sweep.csv", "sweep.png"))
    n = len(args.gamma) * len(args.pe_amplitude)
    from controller.bench.chunks import one_by_one_note

    note = one_by_one_note([scenario])
    if note is not None:
        print(f"note: {note.replace('1 of 1 scenario(s)', 'every scenario')}",
              file=sys.stderr)
    cluster = cluster_from_args(args)
    start = time.perf_counter()
    try:
        rows = run_sweep(scenario, args.gamma, args.pe_amplitude, args.pe_hz, args.workers,
                         progress_for(args, "sweep ", n, "scenarios"), cluster=cluster,
                         chunk_size=args.chunk)
    finally:
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - start
    table, image = write_sweep(rows, args.gamma, args.pe_amplitude, Path(args.out),
                               f"adaptive, task {scenario.task}, p.e. at {args.pe_hz:g} Hz, "
                               f"{scenario.duration:g} s")
    print(f"{'gamma':>8} {'pe cm':>6} {'max e cm':>9} {'rms cm':>7} {'stick':>6} {'drift':>7}")
    for r in rows:
        print(f"{r['gamma']:8g} {100 * r['pe_amplitude_m']:6g} "
              f"{100 * r['max_abs_error_m']:9.3f} {100 * r['rms_error_m']:7.3f} "
              f"{r['stick_fraction']:6.3f} {r['estimate_drift']:7.4f}")
    print(f"{len(rows)} scenarios in {wall:.1f} s ({len(rows) / wall:.2f} /s); "
          f"wrote {table}, {image}")
    return 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="adaptive compensator over gamma x p.e. amplitude",
                       description="Grid of the adaptive compensator over adaptation gain "
                                   "and p.e. amplitude, batched (here or on a Dask "
                                   "cluster); writes sweep.csv and a "
                                   "heat map sweep.png of tracking error and estimate drift.")
    add_scenario_arguments(p)
    p.set_defaults(controller="adaptive")  # the only one the sweep runs (others refused)
    p.add_argument("--gamma", type=float_list, default=[1.0, 10.0, 100.0],
                   help="comma-separated adaptation gains (default 1,10,100)")
    p.add_argument("--pe-amplitude", type=float_list, default=[0.0, 0.005, 0.01, 0.02],
                   help="comma-separated p.e. amplitudes [m], 0 = none")
    p.add_argument("--pe-hz", type=float, default=2.0, help="p.e. frequency [Hz]")
    p.add_argument("--out", default="out/sweep", metavar="DIR")
    add_cluster_arguments(p)
    add_progress_argument(p)
    p.set_defaults(func=cmd_sweep)
