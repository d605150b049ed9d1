"""The identification experiments through the HIL: ``python -m controller
identify`` (the experiments as the node's law) against the emulated drive of either
profile, by the harness of `controller.bench.hil` (`run_hil`), in lockstep or real time.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from controller.bench.hil import run_hil
from controller.bench.hil_results import read_record
from controller.bench.processes import HilError, HilStartError
from controller.bench.profiles import HilConfig
from controller.bench.scenario import Scenario
from controller.law.experiments import Plan
from controller.node import Limits
from plant_emulator.plant.params import PlantParams


class IdentifyHilError(RuntimeError):
    """The HIL could not run (before anything moved: no bus, a node did not start)."""


def plant_overrides(plant: PlantParams) -> dict[str, object]:
    """plant.NAME -> value for every field that differs from the default plant."""
    base = PlantParams()
    return {f"plant.{f.name}": getattr(plant, f.name) for f in dataclasses.fields(plant)
            if getattr(plant, f.name) != getattr(base, f.name)}


def identify_items(plan: Plan) -> list[str]:
    """``--set identify.NAME=VALUE`` options that rebuild the plan's settings in the node."""
    base = type(plan.settings)()
    args = []
    for f in dataclasses.fields(plan.settings):
        value = getattr(plan.settings, f.name)
        if value != getattr(base, f.name):
            if isinstance(value, tuple):
                raise ValueError(f"identify.{f.name} cannot be passed to the node")
            args += ["--set", f"identify.{f.name}={value!r}"]
    return args


def hil_config(plan: Plan, plant: PlantParams, profile: str, mode: str,
               transport: str = "auto", inject: tuple[str, ...] = ()) -> HilConfig:
    w = plan.window
    scenario = Scenario("step", "pid", duration=plan.duration, rate_hz=1.0 / plan.dt,
                        plant=plant, overrides=plant_overrides(plant))
    return HilConfig(scenario, mode=mode, transport=transport,  # type: ignore[arg-type]
                     limits=Limits(w.force_limit, w.x_min, w.x_max, w.v_max),
                     drive=profile, plot=False, log_frames=False,  # type: ignore[arg-type]
                     inject=inject, inject_count=3,
                     stale_cycles=50 if mode == "realtime" else 10,  # as make demo
                     node_command="identify", node_args=tuple(identify_items(plan)))


def run_identify_hil(plan: Plan, plant: PlantParams, profile: str, mode: str, out: Path,
                     transport: str = "auto", x_start: float | None = None,
                     inject: tuple[str, ...] = ()
                     ) -> tuple[dict[str, np.ndarray], int, float, str | None]:
    """(record columns, command delay [ticks], encoder [m], fault or None); `inject`:
    fault classes of `controller.bench.fault_injector` sent during the run (tests)."""
    if x_start is not None and x_start != 0.0:
        raise IdentifyHilError("--x-start is for offline runs (the emulated drive starts "
                               "at x = 0)")
    if plan.x_start != 0.0:
        raise IdentifyHilError("the HIL's emulated drive starts at x = 0: centre the "
                               "window on 0 (x_min = -x_max)")
    try:  # lockstep: every wall-clock window is the harness' lockstep timeout
        cfg = hil_config(plan, plant, profile, mode, transport, inject)
    except ValueError as exc:
        raise IdentifyHilError(str(exc)) from None
    scaling = cfg.scaling  # None: this project's frames, a fixed position LSB
    encoder = cfg.profile.encoder_step(scaling)
    delay = cfg.profile.command_delay
    try:
        result = run_hil(cfg, out / "hil", notice=lambda m: None)
    except HilStartError as exc:  # nothing moved
        raise IdentifyHilError(str(exc)) from None
    except HilError as exc:  # it ran: the controller's record so far is the data
        record = out / "hil" / "controller.csv"
        if not record.exists():
            raise IdentifyHilError(str(exc)) from None
        return read_record(record), delay, encoder, f"the HIL run failed: {exc}"
    cols = dict(result.trace.columns)
    fault = None
    if result.summary.faulted:
        f = result.summary.faults
        what = [f"{e.fault} at tick {e.tick}: {e.reason}" for e in f.controller]
        if f.drive is not None:
            what.append(f"drive safe stop: {f.drive}")
        fault = "; ".join(what) or f"the HIL run faulted (exit codes {result.summary.exit_codes})"
    return cols, delay, encoder, fault
