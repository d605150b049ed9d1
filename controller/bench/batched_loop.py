"""The batched closed loop: N scenarios stepped together, tick by tick.

Timing model and order per tick as `controller.bench.closed_loop.run_closed_loop`: at
tick k (t = k dt) every plant is sampled, every controller computes u_k from it and its
own reference (`controller.law.batched`, compiled), and every plant advances over the
period with u_k held (`plant_emulator.plant.batch_stepper`, ROS3P with error control per
scenario). Each scenario's trace is bit for bit its one-by-one run.

The figures of `controller.bench.metrics.summarize` and `estimate_drift` are accumulated
while the run goes (blocks of ticks, sums in time order), so thousands of scenarios need
no trace; `keep_traces=True` keeps them (the equality tests, or when asked). Scenarios of
one call share the rate and the duration (`controller.bench.chunks` groups them).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from controller.bench.closed_loop import TRACE_COLUMNS, Trace, check_trace_fits
from controller.bench.metrics import ESTIMATES, drift_between
from controller.bench.scenario import Scenario
from controller.bench.summary import Metrics, RunSummary
from controller.law.batched import TELEMETRY, LawBatch, LawSpec, unbatched_reason
from plant_emulator.plant.batch_stepper import PlantBatch

BLOCK_TICKS = 128  # ticks per block of the streamed figures (a few MB at N = 4096)


@dataclass(frozen=True)
class BatchResult:
    """One scenario's summary, its estimate drift (second half) and final estimates;
    `error` is why it has none (its plant diverged), "" when it ran."""

    summary: RunSummary | None
    estimate_drift: float
    final_estimates: dict[str, float] = field(default_factory=dict)
    error: str = ""
    internal_steps: int = 0  # accepted ROS3P steps of its plant over the run
    rejected_steps: int = 0  # and the rejected ones (the batched loop counts both)


def unbatched(s: Scenario) -> str | None:
    """Why `s` runs one by one instead of in a batch (None: it can be batched)."""
    if s.arith != "float":
        return "fixed-point arithmetic (the firmware twin) runs one by one"
    return unbatched_reason(s.controller, s.control.reference())


class _Figures:
    """The running figures of `summarize` over the second half, per scenario."""

    def __init__(self, n: int, n_steps: int, vc: np.ndarray) -> None:
        self.half = n_steps // 2
        self.n_half = n_steps - self.half
        self.vc = vc
        self.max_e = np.zeros(n)
        self.sse = np.zeros(n)
        self.sse_cmd = np.zeros(n)
        self.stuck = np.zeros(n, dtype=np.int64)
        self.max_u = np.zeros(n)
        self.peak_u = np.zeros(n)
        self._work = np.empty((BLOCK_TICKS + 1, n))

    def _sum_in_time_order(self, acc: np.ndarray, sq: np.ndarray) -> None:
        w = self._work[:len(sq) + 1]
        w[0] = acc
        w[1:] = sq
        np.add.accumulate(w, axis=0, out=w)  # ((acc + q_0) + q_1) + ...: each column alone
        acc[:] = w[-1]

    def fold(self, k0: int, x: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        """Rows of ticks k0, k0 + 1, ...: x, v (b x N) and the law's out (b x 4 x N)."""
        u = out[:, 0]
        np.maximum(self.peak_u, np.max(np.abs(u), axis=0), out=self.peak_u)
        first = max(self.half - k0, 0)
        if first >= len(x):
            return
        x, v, u, out = x[first:], v[first:], u[first:], out[first:]
        e = out[:, 3] - x
        np.maximum(self.max_e, np.max(np.abs(e), axis=0), out=self.max_e)
        self._sum_in_time_order(self.sse, e * e)
        e_cmd = out[:, 1] - x
        self._sum_in_time_order(self.sse_cmd, e_cmd * e_cmd)
        self.stuck += np.count_nonzero(np.abs(v) < self.vc, axis=0)
        np.maximum(self.max_u, np.max(np.abs(u), axis=0), out=self.max_u)

    def metrics(self, j: int, duration_s: float) -> Metrics:
        n = self.n_half
        return Metrics(duration_s=duration_s, max_abs_error_m=float(self.max_e[j]),
                       rms_error_m=float(np.sqrt(self.sse[j] / n)),
                       stick_fraction=float(self.stuck[j]) / n,
                       max_abs_force_n=float(self.max_u[j]), peak_force_n=float(self.peak_u[j]),
                       rms_error_cmd_m=float(np.sqrt(self.sse_cmd[j] / n)))


def run_batched_loop(scenarios: Sequence[Scenario], keep_traces: bool = False,
                     progress: Callable[[float], None] | None = None
                     ) -> tuple[list[BatchResult], list[Trace] | None]:
    """Run the scenarios together; their results in order, and their traces if asked
    (TRACE_COLUMNS, then each controller's telemetry, as `run_closed_loop` names them).

    Every scenario must be batchable (`unbatched` is None) and share rate and duration.
    """
    items = list(scenarios)
    if not items:
        return [], [] if keep_traces else None
    for s in items:
        reason = unbatched(s)
        if reason is not None:
            raise ValueError(f"scenario cannot be batched: {reason}")
    s0 = items[0]
    dt, n_steps = s0.control.dt, s0.n_steps
    if any(s.control.dt != dt or s.n_steps != n_steps for s in items):
        raise ValueError("a batch shares one rate and one duration (group the scenarios)")
    if n_steps <= 0:
        raise ValueError(f"duration {s0.duration!r} is shorter than one period {dt!r}")
    n = len(items)
    start = time.perf_counter()
    law = LawBatch([LawSpec(s.controller, s.params, s.control.dt, s.control.reference())
                    for s in items])
    plant = PlantBatch([s.plant for s in items])
    figures = _Figures(n, n_steps, np.array([s.plant.vc for s in items]))
    traces = _TraceStore(items, n_steps) if keep_traces else None
    out = np.empty((BLOCK_TICKS, 4, n))
    xv = np.empty((BLOCK_TICKS, 2, n))
    theta_mid = law.estimates()
    diverged_at: dict[int, float] = {}
    report_every = max(1, n_steps // 100)
    k0 = 0
    for k in range(n_steps):
        j = k - k0
        t = k * dt
        row = out[j]
        law.tick(t, plant.x, plant.v, plant.status, row)
        xv[j] = plant.state[:2]
        if traces is not None:
            traces.record(k, plant, law, row, t)
        if k == figures.half:
            theta_mid = law.estimates()
        if plant.advance(row[0], t, dt):
            for i in np.flatnonzero(plant.status):
                diverged_at.setdefault(int(i), t)
        if j == BLOCK_TICKS - 1 or k == n_steps - 1:
            figures.fold(k0, xv[:j + 1, 0], xv[:j + 1, 1], out[:j + 1])
            k0 = k + 1
        if progress is not None and k % report_every == 0:
            progress(k / n_steps)
    if progress is not None:
        progress(1.0)
    wall_share = (time.perf_counter() - start) / n
    duration_s = float((n_steps - 1) * dt + dt)
    theta_end = law.estimates()
    results = []
    for j, s in enumerate(items):
        if j in diverged_at:
            results.append(BatchResult(None, float("nan"),
                                       error=f"plant integration diverged at "
                                             f"t={diverged_at[j]:g}",
                                       internal_steps=int(plant.steps[j]),
                                       rejected_steps=int(plant.rejected[j])))
            continue
        summary = RunSummary(task=s.task, controller=s.controller, variant=s.variant,
                             arith=s.arith, rate_hz=s.rate_hz, pe=s.pe,
                             overrides=dict(s.overrides),
                             metrics=figures.metrics(j, duration_s), n_steps=n_steps,
                             wall_time_s=wall_share, plant_params=s.plant,
                             controller_params=s.params)
        if s.controller == "adaptive":
            start_j = [float(a) for a in theta_mid[j]]
            end_j = [float(a) for a in theta_end[j]]
            drift = drift_between(start_j, end_j)
            finals = dict(zip(ESTIMATES, end_j, strict=True))
        else:
            drift, finals = 0.0, {}
        results.append(BatchResult(summary, drift, finals,
                                   internal_steps=int(plant.steps[j]),
                                   rejected_steps=int(plant.rejected[j])))
    return results, traces.traces(dt) if traces is not None else None


class _TraceStore:
    """Full per-tick records of every scenario (only when traces are asked for)."""

    def __init__(self, items: list[Scenario], n_steps: int) -> None:
        self.items = items
        names = sorted({name for s in items for name in TELEMETRY[s.controller]})
        self.tele_names = names
        check_trace_fits(n_steps * len(items), len(TRACE_COLUMNS) + len(names))
        n = len(items)
        self.cols = {c: np.empty((n_steps, n)) for c in TRACE_COLUMNS}
        self.tele = {c: np.empty((n_steps, n)) for c in names}
        self._f = np.empty(n)

    def record(self, k: int, plant: PlantBatch, law: LawBatch, row: np.ndarray,
               t: float) -> None:
        c = self.cols
        c["t"][k] = t
        c["x"][k], c["v"][k], c["z"][k] = plant.state[0], plant.state[1], plant.state[2]
        c["u"][k], c["xd"][k], c["vd"][k], c["xd_nom"][k] = row[0], row[1], row[2], row[3]
        c["F"][k] = plant.friction(t, self._f)
        for name in self.tele_names:
            self.tele[name][k] = law.telemetry(name)

    def traces(self, dt: float) -> list[Trace]:
        out = []
        for j, s in enumerate(self.items):
            cols = {c: self.cols[c][:, j].copy() for c in TRACE_COLUMNS}
            cols.update({c: self.tele[c][:, j].copy() for c in TELEMETRY[s.controller]})
            out.append(Trace(dt, cols))
        return out
