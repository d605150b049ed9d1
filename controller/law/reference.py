"""Desired trajectories of the thesis' baseline tasks (chapter 2.3, 5) and p.e. injection.

Every generator gives position, velocity and acceleration consistently (exact derivatives),
so the feed-forward of eq. 2.17 and the error vector e of eq. 3.1 see one trajectory.
Persistent excitation (chapter 3.3, 5) is a sum of sinusoids added to all three.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from controller.law.base import Controller, RefSample

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Ramp:
    """Task 1: xd = rate * t."""

    rate: float = 0.02

    def sample(self, t: float) -> RefSample:
        return RefSample(self.rate * t, self.rate, 0.0)


@dataclass(frozen=True)
class Sine:
    """Task 2 / 2b: xd = amplitude * sin(omega t)."""

    amplitude: float = 0.05
    omega: float = 0.5

    def sample(self, t: float) -> RefSample:
        s, c = math.sin(self.omega * t), math.cos(self.omega * t)
        a, w = self.amplitude, self.omega
        return RefSample(a * s, a * w * c, -a * w * w * s)


@dataclass(frozen=True)
class Step:
    """Task 3: xd = height for t >= 0 (the impulse of the derivative is not fed forward)."""

    height: float = 1.0

    def sample(self, t: float) -> RefSample:
        return RefSample(self.height if t >= 0.0 else 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Tone:
    """One p.e. sinusoid: amplitude [m] * sin(2 pi hz t + phase)."""

    amplitude: float
    hz: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude) and math.isfinite(self.hz)
                and math.isfinite(self.phase)):
            raise ValueError(f"p.e. tone must be finite, got {self!r}")
        if self.hz <= 0:
            raise ValueError(f"p.e. frequency must be > 0 Hz, got {self.hz!r}")

    @classmethod
    def parse(cls, text: str) -> Tone:
        """Parse 'AMP@HZ' or 'AMP@HZ@PHASE_RAD', e.g. '0.01@2' (1 cm at 2 Hz)."""
        parts = text.split("@")
        if len(parts) not in (2, 3):
            raise ValueError(f"p.e. tone {text!r} is not AMP@HZ[@PHASE]")
        try:
            values = [float(s) for s in parts]
        except ValueError:
            raise ValueError(f"p.e. tone {text!r} is not AMP@HZ[@PHASE] (numbers)") from None
        return cls(*values)


@dataclass(frozen=True)
class PersistentExcitation:
    """Sum of sinusoids added to the reference (and consistently to its derivatives)."""

    tones: tuple[Tone, ...] = field(default_factory=tuple)

    def sample(self, t: float) -> RefSample:
        x = v = a = 0.0
        for tone in self.tones:
            w = TWO_PI * tone.hz
            arg = w * t + tone.phase
            s, c = math.sin(arg), math.cos(arg)
            x += tone.amplitude * s
            v += tone.amplitude * w * c
            a -= tone.amplitude * w * w * s
        return RefSample(x, v, a)


Task = Ramp | Sine | Step


@dataclass(frozen=True)
class Reference:
    """Nominal task plus optional p.e.: what the controller is asked to track."""

    task: Task
    pe: PersistentExcitation = field(default_factory=PersistentExcitation)

    def nominal(self, t: float) -> RefSample:
        return self.task.sample(t)

    def sample(self, t: float) -> RefSample:
        base = self.task.sample(t)
        if not self.pe.tones:
            return base
        e = self.pe.sample(t)
        return RefSample(base.xd + e.xd, base.vd + e.vd, base.ad + e.ad)


#: The thesis' baseline tasks by name (task 1 ramp, 2 sine, 2b faster sine, 3 unit step).
TASKS: dict[str, Task] = {
    "ramp": Ramp(0.02),
    "sine": Sine(0.05, 0.5),
    "sine_fast": Sine(0.05, 1.0),
    "step": Step(1.0),
}


def task(name: str) -> Task:
    """Baseline task by name: ramp (task 1), sine (task 2), sine_fast (2b), step (task 3)."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; known: {', '.join(TASKS)}")
    return TASKS[name]


def reference_for(controller: Controller, reference: Reference, t: float) -> RefSample:
    """What the controller is given at t: the reference with p.e., or the nominal one for
    a controller that injects the p.e. itself (`generates_pe`, the firmware step)."""
    if getattr(controller, "generates_pe", False):
        return reference.nominal(t)
    return reference.sample(t)


def extent(reference: Reference, duration: float, dt: float) -> tuple[float, float]:
    """(lowest, highest) position [m] the task needs relative to where it starts (0, the
    axis' position then, included), over ticks 0..round(duration / dt), p.e. included."""
    n = round(duration / dt)
    xs = [reference.sample(k * dt).xd for k in range(n + 1)]
    return min(0.0, *xs), max(0.0, *xs)
