"""One closed-loop scenario: its definition and its run.

A `Scenario` is a control law (`controller.fixed.registry.ControlSpec`: task, controller,
rate, p.e., parameters, arithmetic) plus the plant it runs against and the duration.
Shared by the ``friction-hil`` subcommands, the baselines, batch runs and sweeps; writing
a run's files is `controller.analysis.outputs`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

from controller.bench.closed_loop import Trace, run_closed_loop
from controller.bench.metrics import summarize
from controller.bench.summary import RunSummary
from controller.fixed.registry import ControlSpec, build_controller
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one closed-loop run."""

    task: str
    controller: str = "pid"
    duration: float = 50.0
    rate_hz: float = 1000.0
    pe: tuple[Tone, ...] = ()
    plant: PlantParams = field(default_factory=PlantParams)
    params: ControllerParams = field(default_factory=ControllerParams)
    variant: str = "nominal"
    overrides: dict[str, object] = field(default_factory=dict)  # as recorded in the summary
    arith: str = "float"  # "fixed": the controller's fixed-point twin

    def __post_init__(self) -> None:
        self.control  # noqa: B018  (validates the control law: task, gains, p.e., formats)
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a finite number > 0 s, got {self.duration!r}")

    @cached_property
    def control(self) -> ControlSpec:
        """The control law alone (what the controller node is given)."""
        return ControlSpec(self.task, self.controller, self.rate_hz, self.pe, self.params,
                           self.arith)

    @property
    def n_steps(self) -> int:
        return round(self.duration * self.rate_hz)


def run_summary(s: Scenario, trace: Trace, wall_time_s: float) -> RunSummary:
    """The summary of a finished run of `s`."""
    return RunSummary(task=s.task, controller=s.controller, variant=s.variant, arith=s.arith,
                      rate_hz=s.rate_hz, pe=s.pe, overrides=dict(s.overrides),
                      metrics=summarize(trace, vc=s.plant.vc), n_steps=len(trace["t"]),
                      wall_time_s=wall_time_s, plant_params=s.plant,
                      controller_params=s.params)


def run_scenario(scenario: Scenario, progress: Callable[[float], None] | None = None,
                 ) -> tuple[Trace, RunSummary]:
    """Run the closed loop; returns the trace and its summary."""
    s = scenario
    controller = build_controller(s.control)
    start = time.perf_counter()
    trace = run_closed_loop(controller, Plant(s.plant), s.control.reference(), s.duration,
                            progress=progress)
    return trace, run_summary(s, trace, time.perf_counter() - start)
