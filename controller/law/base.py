"""The common controller interface: one fixed-step `step()` per control period."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class RefSample:
    """Desired trajectory at one sample: position xd, velocity vd, acceleration ad."""

    xd: float
    vd: float
    ad: float


class Controller(Protocol):
    """A fixed-step controller: `step` is called once per period `dt` (seconds)."""

    dt: float

    def reset(self) -> None:
        """Return to the initial state (integrators, estimates)."""
        ...

    def step(self, x: float, v: float, ref: RefSample) -> float:
        """Force command [N] from measured position x, velocity v and the reference."""
        ...

    def telemetry(self) -> dict[str, float]:
        """Internal signals worth logging (estimates, integrator), by name."""
        ...
