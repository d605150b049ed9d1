"""Controllers by name and arithmetic, and `ControlSpec`: one control law fully named.

The float laws are `controller.law.registry.CONTROLLERS`; the fixed-point twins (the
firmware step) are here. `build_controller` makes the controller a spec names, in either
arithmetic; the offline bench, the controller node and the analyses all build through it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from controller.fixed.compensator import FixedAdaptiveCompensator
from controller.law.base import Controller
from controller.law.params import ControllerParams
from controller.law.reference import TASKS, PersistentExcitation, Reference, Tone, task
from controller.law.registry import CONTROLLERS

#: Controllers with a fixed-point (firmware) twin, for `arith="fixed"`: factory(params, dt,
#: pe=tones); the twin injects the p.e. itself, as the drive's firmware would.
FIXED_CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "adaptive": FixedAdaptiveCompensator,
}
ARITHMETIC = ("float", "fixed")
#: A p.e. amplitude must stay inside the position range FEEDBACK carries (+-4 m).
PE_AMPLITUDE_MAX = 4.0


@dataclass(frozen=True)
class ControlSpec:
    """One control law: the task it tracks, the controller, its rate, p.e., parameters and
    arithmetic (everything the controller node needs; a `Scenario` adds the plant)."""

    task: str
    controller: str = "pid"
    rate_hz: float = 1000.0
    pe: tuple[Tone, ...] = ()
    params: ControllerParams = field(default_factory=ControllerParams)
    arith: str = "float"  # "fixed": the controller's fixed-point twin (FIXED_CONTROLLERS)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate must be a finite number > 0 Hz, got {self.rate_hz!r}")
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; known: {', '.join(TASKS)}")
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r}; known: "
                             f"{', '.join(CONTROLLERS)}")
        if self.arith not in ARITHMETIC:
            raise ValueError(f"arith must be one of {ARITHMETIC}, got {self.arith!r}")
        if self.arith == "fixed" and self.controller not in FIXED_CONTROLLERS:
            raise ValueError(f"controller {self.controller!r} has no fixed-point twin; "
                             f"fixed arithmetic exists for {', '.join(FIXED_CONTROLLERS)}")
        nyquist = self.rate_hz / 2.0
        for j, tone in enumerate(self.pe):
            if not tone.hz < nyquist:
                raise ValueError(f"p.e. tone {j}: {tone.hz:g} Hz is not below the Nyquist "
                                 f"rate of the loop ({nyquist:g} Hz at {self.rate_hz:g} Hz): "
                                 "the controller would see an alias")
            if not abs(tone.amplitude) < PE_AMPLITUDE_MAX:
                raise ValueError(f"p.e. tone {j}: amplitude {tone.amplitude:g} m is not below "
                                 f"{PE_AMPLITUDE_MAX:g} m, the position range FEEDBACK "
                                 "carries")
        try:  # gains, Lyapunov design, formats of the fixed twin: refused before any run
            build_controller(self)
        except ValueError as exc:
            raise ValueError(f"controller {self.controller!r} ({self.arith}): {exc}") from None

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    def reference(self) -> Reference:
        """The task with its p.e.: what the controller is asked to track."""
        return Reference(task(self.task), PersistentExcitation(self.pe))


def build_controller(spec: ControlSpec) -> Controller:
    """The spec's controller: float reference, or its fixed-point twin."""
    if spec.arith == "fixed":
        return FIXED_CONTROLLERS[spec.controller](spec.params, spec.dt, pe=spec.pe)
    return CONTROLLERS[spec.controller](spec.params, spec.dt)
