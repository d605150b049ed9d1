"""The offline bench: controller and plant in a fixed-step closed loop.

Timing model (shared with the lockstep HIL): at tick k the plant state is sampled, the
controller computes u_k with no computational delay, and u_k is held over [t_k, t_k+1).

Optional wire model (`WireModel`): what the CAN link does to the loop, so the offline bench
reproduces a HIL run bit for bit: the controller sees x, v as the feedback carries them
(FEEDBACK, or CiA 402's position and velocity in increments), the plant gets u as the
command carries it (FORCE_CMD, or target torque in per mille), and over interval k the
drive holds the command of an earlier tick: k - 1 for CiA 402's synchronous RPDO (one
period of delay), or, replaying a real-time run, whatever the drive's record says.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.bus.canopen.cia402 import INT32_MAX, AxisScaling
from controller.law.base import Controller
from controller.law.reference import Reference, reference_for
from controller.runtime.records import write_csv
from plant_emulator.plant.stepper import Plant, PlantState

TRACE_COLUMNS = ("t", "x", "v", "z", "xd", "vd", "u", "F", "xd_nom")
#: Extra columns of a run with a wire model: what crossed the link.
WIRE_COLUMNS = ("x_meas", "v_meas", "u_applied")


@dataclass
class Trace:
    """Per-tick record of a run; arrays share one length n_steps."""

    dt: float
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def names(self) -> list[str]:
        return list(self.columns)


@dataclass(frozen=True)
class WireModel:
    """The CAN link between controller and plant.

    feedback(x, v) -> the (x, v) the controller receives; force(u) -> the force the plant
    applies for a command u. applied (optional, one entry per tick): the tick whose
    command the drive holds over interval k (k itself when the command met its deadline,
    an earlier tick on a miss, -1 for none, i.e. zero force / safe torque off); without
    it, interval k applies the command of tick k - delay (none before tick 0). answered
    (optional, one entry per tick): False where the controller had no sample of tick k
    (a CiA 402 master whose TPDOs came after the next SYNC): no step there, its columns
    NaN, as in its record; a drive that labels a late command with that tick (it labels
    by arrival) applied the last command sent before it.
    """

    feedback: Callable[[float, float], tuple[float, float]]
    force: Callable[[float], float]
    applied: Sequence[int] | None = None
    delay: int = 0
    answered: Sequence[bool] | None = None
    #: The same two on arrays (N axes at once, `controller.bench.identify_batch`), bit for
    #: bit the scalar ones element by element.
    feedback_batch: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] \
        | None = None
    force_batch: Callable[[np.ndarray], np.ndarray] | None = None

    @classmethod
    def can(cls, applied: Sequence[int] | None = None) -> WireModel:
        """The DBC's formats: FEEDBACK position/velocity, FORCE_CMD force (senders saturate)."""
        from controller.bus.own import dbc, frames  # lazy: keeps the plain bench free of cantools

        fx = dbc.signal_format("FEEDBACK", "Position")
        fv = dbc.signal_format("FEEDBACK", "Velocity")
        fu = dbc.signal_format("FORCE_CMD", "Force")

        def wire(fmt: dbc.SignalFormat, value: float) -> float:
            return frames.from_raw(fmt, frames.quantize(fmt, value).raw)

        def wire_n(fmt: dbc.SignalFormat, value: np.ndarray) -> np.ndarray:
            """`wire` on an array (finite values): `frames.quantize`'s exact rounding
            (qformat.round_half_away: trunc, then away from zero at |q - i| >= 0.5),
            saturated; the power-of-two scale makes both products exact."""
            q = value / fmt.scale
            i = np.trunc(q)
            with np.errstate(invalid="ignore"):  # inf - inf: no step, as for the scalar
                i += np.where(np.abs(q - i) >= 0.5, np.sign(q), 0.0)
            return np.clip(i, fmt.raw_min, fmt.raw_max) * fmt.scale + 0.0  # no -0.0

        return cls(lambda x, v: (wire(fx, x), wire(fv, v)), lambda u: wire(fu, u), applied,
                   feedback_batch=lambda x, v: (wire_n(fx, x), wire_n(fv, v)),
                   force_batch=lambda u: wire_n(fu, u))

    @classmethod
    def cia402(cls, scaling: AxisScaling, applied: Sequence[int] | None = None,
               answered: Sequence[bool] | None = None) -> WireModel:
        """CiA 402 cyclic synchronous torque: position and velocity in whole increments
        (0x6064, 0x606C), the force as target torque in per mille of the rated torque
        (0x6071, rounded half away from zero, limited to 0x6072), applied one SYNC later."""
        def feedback(x: float, v: float) -> tuple[float, float]:
            return scaling.metres(scaling.increments(x)), scaling.metres(scaling.increments(v))

        def force(u: float) -> float:
            return scaling.force_n(scaling.torque_permille(u))

        def rounded(q: np.ndarray) -> np.ndarray:
            """cia402._round_half_away on an array (+0.0 where it gives int 0)."""
            return np.copysign(np.floor(np.abs(q) + 0.5), q) + 0.0

        def feedback_n(x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            ipm, lo, hi = scaling.increments_per_m, -INT32_MAX - 1, INT32_MAX
            return (np.clip(rounded(x * ipm), lo, hi) / ipm,
                    np.clip(rounded(v * ipm), lo, hi) / ipm)

        def force_n(u: np.ndarray) -> np.ndarray:
            lim = scaling.max_torque_permille
            return np.clip(rounded(u / scaling.newton_per_permille), -lim, lim) \
                * scaling.newton_per_permille

        return cls(feedback, force, applied, delay=1, answered=answered,
                   feedback_batch=feedback_n, force_batch=force_n)


def write_trace_csv(path: Path, trace: Trace) -> Path:
    """trace.csv: one column per trace signal, 10 significant digits."""
    names = trace.names
    rows = zip(*(trace[name].tolist() for name in names), strict=True)
    return write_csv(path, names, rows, float_format=lambda v: f"{v:.10g}")


BYTES_PER_VALUE = 40  # a float in a Python list (24 + 8) while running, 8 in the array after


def available_memory() -> int:
    """Bytes the kernel says can be allocated without swapping (MemAvailable)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def check_trace_fits(n_steps: int, n_columns: int, share: float = 0.5) -> None:
    """Refuse (ValueError) a run whose trace would take more than `share` of the memory
    available, before it starts."""
    need = n_steps * n_columns * BYTES_PER_VALUE
    have = available_memory()
    if need > share * have:
        raise ValueError(f"a trace of {n_steps} steps x {n_columns} columns needs about "
                         f"{need / 2**30:.3g} GiB, more than half the {have / 2**30:.3g} GiB "
                         "available: shorten the duration or lower the rate")


class PlantLike:
    """What the loop needs from a plant (Plant or RadauPlant)."""

    def advance(self, state: PlantState, force: float, dt: float) -> PlantState: ...


def run_closed_loop(controller: Controller, plant: Plant | PlantLike, reference: Reference,
                    duration: float, state: PlantState | None = None,
                    progress: Callable[[float], None] | None = None,
                    wire: WireModel | None = None) -> Trace:
    """Run `duration` seconds at the controller's period and return the trace.

    With `wire`, the loop goes through the link model and the trace gains WIRE_COLUMNS.
    """
    dt = controller.dt
    n = round(duration / dt)
    if n <= 0:
        raise ValueError(f"duration {duration!r} is shorter than one period {dt!r}")
    if wire is not None and wire.applied is not None and len(wire.applied) < n:
        raise ValueError(f"wire.applied has {len(wire.applied)} entries for {n} ticks")
    if wire is not None and wire.answered is not None and len(wire.answered) < n:
        raise ValueError(f"wire.answered has {len(wire.answered)} entries for {n} ticks")
    check_trace_fits(n, len(TRACE_COLUMNS) + len(WIRE_COLUMNS) * (wire is not None)
                     + len(controller.telemetry()))
    s = state or PlantState()
    friction = plant.friction if isinstance(plant, Plant) else Plant(plant.params).friction
    cols: dict[str, list[float]] = {c: [] for c in TRACE_COLUMNS}
    if wire is not None:
        cols.update({c: [] for c in WIRE_COLUMNS})
    sent: list[float] = []  # wire force of every tick's command (replaying held commands)
    tele: dict[str, list[float]] = {}
    report_every = max(1, n // 100)
    for k in range(n):
        t = k * dt
        s = PlantState(s.x, s.v, s.z, s.ua, t, s.h)  # pin time to the tick grid
        ref = reference.sample(t)
        ref_in = reference_for(controller, reference, t)
        if wire is None:
            u = u_plant = controller.step(s.x, s.v, ref_in)
        else:
            if wire.answered is None or wire.answered[k]:
                xm, vm = wire.feedback(s.x, s.v)
                u = controller.step(xm, vm, ref_in)
                sent.append(wire.force(u))
            else:  # the controller never saw tick k: nothing computed, nothing sent
                xm = vm = u = math.nan
                sent.append(math.nan)
            j = k - wire.delay if wire.applied is None else wire.applied[k]
            if j > k:
                raise ValueError(f"wire.applied[{k}] = {j} is a future tick")
            if wire.answered is not None:  # the drive labels a command by when it came:
                while j >= 0 and not wire.answered[j]:  # the last one sent is what it got
                    j -= 1
            u_plant = sent[j] if j >= 0 else 0.0  # before tick 0: nothing applied yet
            cols["x_meas"].append(xm)
            cols["v_meas"].append(vm)
            cols["u_applied"].append(u_plant)
        cols["t"].append(t)
        cols["x"].append(s.x)
        cols["v"].append(s.v)
        cols["z"].append(s.z)
        cols["xd"].append(ref.xd)
        cols["vd"].append(ref.vd)
        cols["u"].append(u)
        cols["F"].append(friction(s))
        cols["xd_nom"].append(reference.nominal(t).xd)
        answered = wire is None or wire.answered is None or wire.answered[k]
        for key, value in controller.telemetry().items():
            tele.setdefault(key, []).append(value if answered else math.nan)
        s = plant.advance(s, u_plant, dt)
        if progress is not None and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    columns = {c: np.asarray(vals) for c, vals in cols.items()}
    columns.update({c: np.asarray(vals) for c, vals in tele.items()})
    return Trace(dt, columns)
