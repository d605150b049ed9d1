"""Sweeps (controller.analysis.sweep) run batched: every row is the one-by-one run's."""

from __future__ import annotations

from controller.analysis.sweep import run_sweep, sweep_grid
from controller.bench.chunks import run_one
from controller.bench.scenario import Scenario


def test_batched_sweep_rows_are_the_one_by_one_figures() -> None:
    base = Scenario("sine", "adaptive", 2.0)
    gammas, amps = [1.0, 100.0], [0.0, 0.01]
    rows = run_sweep(base, gammas, amps, 2.0, workers=1)
    for row, s in zip(rows, sweep_grid(base, gammas, amps, 2.0), strict=True):
        alone = run_one(s)
        m = alone.summary.metrics
        assert (row["max_abs_error_m"], row["rms_error_m"], row["stick_fraction"],
                row["max_abs_force_n"], row["rms_error_cmd_m"]) == (
            m.max_abs_error_m, m.rms_error_m, m.stick_fraction, m.max_abs_force_n,
            m.rms_error_cmd_m)
        assert row["estimate_drift"] == alone.estimate_drift
