"""Figures of merit (controller.bench.metrics) on constructed traces."""

from __future__ import annotations

import numpy as np
import pytest

from controller.bench.closed_loop import Trace
from controller.bench.metrics import (
    estimate_drift,
    max_abs_error_cmd,
    second_half,
    stick_episodes,
    summarize,
)


def _trace(n: int = 1000, dt: float = 1e-3, **cols: np.ndarray) -> Trace:
    t = np.arange(n) * dt
    base = {"t": t, "x": np.zeros(n), "v": np.zeros(n), "xd_nom": np.zeros(n),
            "xd": np.zeros(n), "u": np.zeros(n)}
    base.update(cols)
    return Trace(dt, base)


def test_summary_is_over_the_second_half() -> None:
    n = 1000
    x = np.where(np.arange(n) < n // 2, 5.0, 0.01)  # a large error in the first half only
    u = np.where(np.arange(n) < n // 2, 9.0, -2.0)
    m = summarize(_trace(x=x, u=u, v=np.full(n, 1e-3)))
    assert m.max_abs_error_m == pytest.approx(0.01) and m.rms_error_m == pytest.approx(0.01)
    assert m.max_abs_force_n == 2.0 and m.peak_force_n == 9.0
    assert m.stick_fraction == 0.0 and m.duration_s == pytest.approx(1.0)
    assert second_half(_trace()) == slice(500, 1000)


def test_stick_fraction_and_episodes() -> None:
    n = 1000
    v = np.full(n, 1e-2)
    v[600:900] = 0.0  # stuck 0.3 s with error 0.05 at its start
    xd = np.full(n, 0.05)
    tr = _trace(v=v, xd_nom=xd)
    assert summarize(tr).stick_fraction == pytest.approx(0.6)
    eps = stick_episodes(tr, min_duration=0.2)
    assert len(eps) == 1 and eps[0][0] == pytest.approx(0.6) and eps[0][2] == 0.05
    assert stick_episodes(tr, min_duration=0.5) == []


def test_estimate_drift_relative_to_mid_run() -> None:
    n = 1000
    b = np.concatenate([np.full(500, 1.0), np.linspace(1.0, 2.0, 500)])
    tr = _trace(b_hat=b, alpha0_hat=np.zeros(n), alpha1_hat=np.zeros(n))
    assert estimate_drift(tr) == pytest.approx(1.0)
    assert estimate_drift(_trace()) == 0.0  # no estimates


def test_error_against_the_command_uses_xd_not_xd_nom() -> None:
    n = 1000
    m = summarize(_trace(xd=np.full(n, 0.02), xd_nom=np.full(n, 0.01)))
    assert m.rms_error_m == pytest.approx(0.01) and m.rms_error_cmd_m == pytest.approx(0.02)
    xd = np.full(n, 0.02)
    xd[n // 2 - 1], xd[n - 1] = 0.5, -0.03  # the first half does not count
    assert max_abs_error_cmd(_trace(xd=xd, xd_nom=np.full(n, 0.01))) == 0.03
