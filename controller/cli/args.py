"""Shared options of the subcommands that define a control law, and their validation.

`add_control_arguments` / `control_from_args`: task, controller, duration, rate, p.e.,
``--set controller.NAME=VALUE`` and arithmetic, into a `ControlSpec` (what the controller
node needs; nothing here imports the plant). The plant's options (variant, ``--set
plant.NAME=VALUE``) are added by `controller.cli.scenario_args`.
"""

from __future__ import annotations

import argparse
import math
import re
import tempfile
from pathlib import Path

from controller.cli.errors import CliError, require_extra
from controller.fixed.registry import ARITHMETIC, ControlSpec
from controller.law.params import ControllerParams
from controller.law.reference import TASKS, Tone
from controller.law.registry import CONTROLLERS
from controller.runtime.overrides import OverrideError, apply_overrides, assigned_values


def add_control_arguments(p: argparse.ArgumentParser, set_scopes: str = "controller",
                          duration: float | None = None, task: str | None = None) -> None:
    """Options that define a control law (`ControlSpec`) and its duration (--task and
    --duration required, unless a default `task` / `duration` is given)."""
    p.add_argument("--task", required=task is None, default=task, choices=list(TASKS),
                   help="baseline task" + (f" (default {task})" if task is not None else ""))
    p.add_argument("--controller", default="pid", choices=list(CONTROLLERS),
                   help="compensator (default: pid)")
    p.add_argument("--duration", type=float, required=duration is None, default=duration,
                   metavar="SECONDS", help="simulated time [s]" + (
                       f" (default {duration:g})" if duration is not None else ""))
    p.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                   help="control rate [Hz] (default: 1000)")
    if hasattr(p, "_negative_number_matcher"):  # --pe -0.01@2: a value, not an option
        p._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.?\d+(?:[eE][-+]?\d+)?(?:@|$)")
    p.add_argument("--pe", action="append", default=[], metavar="AMP@HZ[@PHASE]",
                   help="p.e. tone added to the reference, amplitude [m] @ frequency [Hz] "
                        "[@ phase rad], e.g. 0.01@2; repeatable")
    scopes = "|".join(f"{s}.NAME=VALUE" for s in set_scopes.split("|"))
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar=scopes,
                   help=f"override a {'PlantParams / ' if 'plant' in set_scopes else ''}"
                        "ControllerParams field, e.g. "
                        f"{'plant.sigma0=2e5 or ' if 'plant' in set_scopes else ''}"
                        "controller.detune=-0.1; repeatable")
    p.add_argument("--arith", default="float", choices=list(ARITHMETIC),
                   help="float reference or the fixed-point firmware twin (default float)")


def parse_tones(texts: list[str]) -> tuple[Tone, ...]:
    """--pe AMP@HZ[@PHASE] items as tones; raises CliError naming the bad one."""
    try:
        return tuple(Tone.parse(text) for text in texts)
    except ValueError as exc:
        raise CliError(f"--pe: {exc}") from None


def check_timing(duration: float, rate: float) -> None:
    """--duration and --rate: finite, > 0, at least two periods."""
    if not (math.isfinite(duration) and duration > 0):
        raise CliError(f"--duration must be a finite number > 0, got {duration!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise CliError(f"--rate must be a finite number > 0 Hz, got {rate!r}")
    if round(duration * rate) < 2:
        raise CliError(f"--duration {duration:g} s at --rate {rate:g} Hz "
                       "is shorter than two control periods")


def apply_set(base: dict[str, object], items: list[str]) -> tuple[dict[str, object],
                                                                   dict[str, object]]:
    """``--set`` items applied to the dataclasses of `base` by scope; (targets, the values
    assigned, as recorded in a summary). Raises CliError."""
    try:
        targets = apply_overrides(base, items)
    except OverrideError as exc:
        raise CliError(f"--set: {exc}") from None
    return targets, assigned_values(targets, items)


def control_from_args(args: argparse.Namespace) -> ControlSpec:
    """Validate the control options into a `ControlSpec`; raises CliError."""
    check_timing(args.duration, args.rate)
    tones = parse_tones(args.pe)
    targets, _ = apply_set({"controller": ControllerParams()}, args.overrides)
    try:
        return ControlSpec(args.task, args.controller, args.rate, tones,
                           targets["controller"], args.arith)  # type: ignore[arg-type]
    except ValueError as exc:
        raise CliError(str(exc)) from None


def check_out_dir(out: str | None, files: tuple[str, ...] = ("summary.json",)) -> None:
    """Before anything runs: `out` must be a folder we can write, or one we can create.

    Missing parents are created only under the working directory (``out/run``); a folder
    elsewhere needs its parent to exist, so a typo never makes folders at the root. The
    output `files` must not exist as folders; a probe file is written and removed. A PNG
    among them needs the ``[plot]`` extra (matplotlib)."""
    if out is None:
        return
    figures = [name for name in files if name.endswith(".png")]
    if figures:
        require_extra("plot", figures[0])
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise CliError(f"--out {out!r} exists and is not a directory")
    absolute = path.resolve()
    cwd = Path.cwd().resolve()
    if not path.exists():
        parent = absolute.parent
        if not parent.exists() and not absolute.is_relative_to(cwd):
            raise CliError(f"--out {out!r}: its parent {str(parent)!r} does not exist (only "
                           "folders under the working directory are made with their "
                           "parents)")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CliError(f"--out {out!r}: cannot create it: {exc.strerror}") from None
    for name in files:
        if (path / name).is_dir():
            raise CliError(f"--out {out!r}: {name} there is a folder, not a file")
    try:
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError as exc:
        raise CliError(f"--out {out!r} is not writable: {exc.strerror}") from None


def float_list(text: str) -> list[float]:
    """A comma-separated list of finite numbers >= 0 (argparse type)."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}") from None
    if not values or not all(math.isfinite(v) and v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"need finite numbers >= 0: {text!r}")
    return values
