"""Options that define a `Scenario`: the control law (`controller.cli.args`) plus the
plant (robustness variant, ``--set plant.NAME=VALUE``)."""

from __future__ import annotations

import argparse

from controller.bench.scenario import Scenario
from controller.cli.args import add_control_arguments, apply_set, check_timing, parse_tones
from controller.cli.errors import CliError
from controller.law.params import ControllerParams
from plant_emulator.plant.params import VARIANTS, variant


def add_scenario_arguments(p: argparse.ArgumentParser, duration: float | None = None,
                           task: str | None = None) -> None:
    """Options that define a `Scenario` (shared by run-type subcommands); `duration`,
    `task`: defaults for --duration and --task (else they are required)."""
    add_control_arguments(p, set_scopes="plant|controller", duration=duration, task=task)
    p.add_argument("--variant", default="nominal", choices=list(VARIANTS),
                   help="plant robustness variant (chapter 5.3), applied before --set")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Validate scenario options into a `Scenario`; raises CliError."""
    check_timing(args.duration, args.rate)
    tones = parse_tones(args.pe)
    targets, assigned = apply_set({"plant": variant(args.variant),
                                   "controller": ControllerParams()}, args.overrides)
    try:
        return Scenario(
            task=args.task, controller=args.controller, duration=args.duration,
            rate_hz=args.rate, pe=tones, plant=targets["plant"],  # type: ignore[arg-type]
            params=targets["controller"], variant=args.variant,  # type: ignore[arg-type]
            overrides=assigned, arith=getattr(args, "arith", "float"),
        )
    except ValueError as exc:
        raise CliError(str(exc)) from None
