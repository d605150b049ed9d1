"""Figures of merit of a run over its second half (after transients), as the thesis
reads its figures: tracking error, sticking, force level, stick episodes, estimate drift."""

from __future__ import annotations

import math

import numpy as np

from controller.bench.closed_loop import Trace
from controller.bench.summary import Metrics

ESTIMATES = ("b_hat", "alpha0_hat", "alpha1_hat")


def second_half(trace: Trace) -> slice:
    n = len(trace["t"])
    return slice(n // 2, n)


def mean_in_time_order(values: np.ndarray) -> float:
    """Mean with the sum taken sample after sample, ((q0 + q1) + q2) + ..., the order in
    which a streamed run (`controller.bench.batched_loop`) accumulates it, so both give the
    same bits (numpy's own mean sums pairwise)."""
    return float(np.add.accumulate(values)[-1] / len(values))


def summarize(trace: Trace, vc: float = 1e-4) -> Metrics:
    """Tracking error to the nominal trajectory (no p.e.), sticking share and force level."""
    h = second_half(trace)
    e = trace["xd_nom"][h] - trace["x"][h]
    e_cmd = trace["xd"][h] - trace["x"][h]
    u = trace["u"]
    return Metrics(
        duration_s=float(trace["t"][-1] + trace.dt),
        max_abs_error_m=float(np.max(np.abs(e))),
        rms_error_m=math.sqrt(mean_in_time_order(e * e)),
        stick_fraction=float(np.count_nonzero(np.abs(trace["v"][h]) < vc)) / len(e),
        max_abs_force_n=float(np.max(np.abs(u[h]))),
        peak_force_n=float(np.max(np.abs(u))),
        rms_error_cmd_m=math.sqrt(mean_in_time_order(e_cmd * e_cmd)),
    )


def max_abs_error_cmd(trace: Trace) -> float:
    """Second-half max |xd - x|: the loop's own tracking error (eq. 3.1, xd with the p.e.),
    beside `Metrics.rms_error_cmd_m`."""
    h = second_half(trace)
    return float(np.max(np.abs(trace["xd"][h] - trace["x"][h])))


def stick_episodes(trace: Trace, vc: float = 1e-4, min_duration: float = 0.2
                   ) -> list[tuple[float, float, float]]:
    """Intervals where |v| < vc for at least `min_duration` s: (t_start, t_end, error).

    `error` is xd_nom - x at the start of the episode; for a regulation task it is the
    hunting amplitude of that half-cycle (thesis fig. 2-9).
    """
    t, v = trace["t"], trace["v"]
    e = trace["xd_nom"] - trace["x"]
    stuck = np.concatenate(([False], np.abs(v) < vc, [False]))
    change = np.flatnonzero(np.diff(stuck.astype(np.int8)))
    starts, ends = change[0::2], change[1::2] - 1
    return [(float(t[a]), float(t[b]), float(e[a]))
            for a, b in zip(starts, ends, strict=True) if t[b] - t[a] >= min_duration]


def estimate_drift(trace: Trace) -> float:
    """Change of theta_hat over the second half, relative to its norm at mid-run.

    0 for controllers without estimates; a bounded, converged estimate gives ~0, the
    drift of chapter 3 (no p.e.) a value that grows with the run.
    """
    if not all(name in trace.columns for name in ESTIMATES):
        return 0.0
    mid = len(trace["t"]) // 2
    return drift_between([float(trace[n][mid]) for n in ESTIMATES],
                         [float(trace[n][-1]) for n in ESTIMATES])


def drift_between(start: list[float], end: list[float]) -> float:
    """|end - start| / |start| (|start| = 0 counts as 1): `estimate_drift` of two estimates."""
    norm = math.sqrt(sum(a * a for a in start)) or 1.0
    return math.sqrt(sum((b - a) ** 2 for a, b in zip(start, end, strict=True))) / norm
