"""The identification experiments on N axes at once: the batched offline loop.

The same `IdentificationProgram` (one per axis: the experiments adapt to what each axis
shows) against N plants advanced together (`plant_emulator.plant.batch_stepper`, the
compiled ROS3P of the one-by-one plant), through the wire model of a profile applied to
all N at once (`WireModel.feedback_batch` / `force_batch`: the same roundings on arrays).
Timing and order per tick as `controller.bench.closed_loop.run_closed_loop`, so each
axis' trace is bit for bit its one-by-one `controller.bench.identify_run.
run_identification` (tests/controller/bench/test_identify_batch.py). Used by the
Monte-Carlo study of identification errors (benchmarks/identify_montecarlo.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from controller.bench.closed_loop import TRACE_COLUMNS, WIRE_COLUMNS, Trace, check_trace_fits
from controller.bench.identify_run import WireInfo, wire_for
from controller.bus.canopen.cia402 import AxisScaling
from controller.law.experiments import IdentificationProgram, Plan
from controller.law.reference import Reference, Step
from plant_emulator.plant.batch_stepper import PlantBatch
from plant_emulator.plant.params import PlantParams


class BatchDiverged(RuntimeError):
    """A plant's integration diverged (its index and time in the message)."""


def run_identification_batch(plan: Plan, plants: Sequence[PlantParams],
                             profile: str = "cia402", scaling: AxisScaling | None = None,
                             progress: Callable[[float], None] | None = None,
                             ) -> tuple[list[Trace], list[IdentificationProgram], WireInfo]:
    """Run the plan on every axis of `plants` together; one trace (with the wire
    columns and the program's telemetry) and one program per axis, in order."""
    wire, info = wire_for(profile, scaling)
    if wire.feedback_batch is None or wire.force_batch is None:
        raise ValueError(f"profile {profile!r} has no batched wire model")
    n_axes, dt, n = len(plants), plan.dt, plan.ticks
    if n_axes == 0:
        return [], [], info
    programs = [IdentificationProgram(plan) for _ in plants]
    tele_names = list(programs[0].telemetry())
    names = [*TRACE_COLUMNS, *WIRE_COLUMNS]
    check_trace_fits(n * n_axes, len(names) + len(tele_names))
    cols = {c: np.empty((n, n_axes)) for c in names}
    tele = np.empty((n, n_axes * len(tele_names)))  # axis by axis, each its names' order
    plant = PlantBatch(plants)
    plant.state[0] = plan.x_start
    reference = Reference(Step(0.0))
    sent = np.empty((n, n_axes))  # the wire force of every tick's command
    zero = np.zeros(n_axes)
    friction = np.empty(n_axes)
    report_every = max(1, n // 100)
    for k in range(n):
        t = k * dt
        ref = reference.sample(t)
        xm, vm = wire.feedback_batch(plant.x, plant.v)
        u = np.array([p.step(x, v, None) for p, x, v in
                      zip(programs, xm.tolist(), vm.tolist(), strict=True)])
        sent[k] = wire.force_batch(u)
        j = k - wire.delay
        u_plant = sent[j] if j >= 0 else zero
        row = {"t": t, "x": plant.x, "v": plant.v, "z": plant.z, "xd": ref.xd,
               "vd": ref.vd, "u": u, "F": plant.friction(t, friction),
               "xd_nom": reference.nominal(t).xd, "x_meas": xm, "v_meas": vm,
               "u_applied": u_plant}
        for c, value in row.items():
            cols[c][k] = value
        tele[k] = [value for p in programs for value in p.telemetry().values()]
        if plant.advance(np.ascontiguousarray(u_plant), t, dt):
            bad = int(np.flatnonzero(plant.status)[0])
            raise BatchDiverged(f"axis {bad}: the plant's integration diverged at t = {t:g} s")
        if progress is not None and k % report_every == 0:
            progress(k / n)
    if progress is not None:
        progress(1.0)
    m = len(tele_names)
    traces = [Trace(dt, {**{c: cols[c][:, i].copy() for c in names},
                         **{c: tele[:, i * m + j].copy() for j, c in enumerate(tele_names)}})
              for i in range(n_axes)]
    return traces, programs, info
