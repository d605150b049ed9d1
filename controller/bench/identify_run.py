"""The identification experiments offline: `IdentificationProgram` against the plant
library through the CAN wire model of a drive profile (`WireModel`), as the HIL would.

The profiles: ``friction-hil`` (this project's frames: Q2.21 position and velocity, Q15.16
force, no delay) and ``cia402`` (position and velocity in encoder increments, torque in
per mille, one SYNC of delay).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller.bench.closed_loop import Trace, WireModel, run_closed_loop
from controller.bench.profiles import profile_named
from controller.bus.canopen.cia402 import AxisScaling
from controller.law.experiments import IdentificationProgram, Plan
from controller.law.reference import Reference, Step
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState


@dataclass(frozen=True)
class WireInfo:
    """What the identification needs to know of the link: the command delay [ticks] and
    the encoder's resolution (one position increment) [m]."""

    profile: str
    delay: int
    encoder: float


def wire_for(profile: str, scaling: AxisScaling | None = None) -> tuple[WireModel, WireInfo]:
    """The wire model of a profile and what the fit needs of it."""
    p = profile_named(profile)
    return p.wire_model(scaling), WireInfo(p.name, p.command_delay, p.encoder_step(scaling))


def run_identification(plan: Plan, plant: PlantParams, profile: str = "cia402",
                       scaling: AxisScaling | None = None, x_start: float | None = None,
                       progress: Callable[[float], None] | None = None,
                       ) -> tuple[Trace, IdentificationProgram, WireInfo]:
    """Run the plan's experiments in the closed loop; the trace has the wire columns."""
    wire, info = wire_for(profile, scaling)
    program = IdentificationProgram(plan)
    x0 = plan.x_start if x_start is None else x_start
    trace = run_closed_loop(program, Plant(plant), Reference(Step(0.0)), plan.duration,
                            state=PlantState(x=x0), progress=progress, wire=wire)
    return trace, program, info
