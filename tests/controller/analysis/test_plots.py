"""What the figures show (controller.analysis.plots, sweep): the plant's true parameters
beside the estimates with units, the force a drive applied (not the NaN of a faulted
controller), late ticks and faults marked; the sweep's error to the commanded and to the
nominal trajectory, and the drift defined."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from controller.analysis.plots import HilMarks, trace_figure
from controller.analysis.sweep import DRIFT_DEFINITION, sweep_figure, write_sweep
from controller.bench.closed_loop import Trace
from controller.bench.extras import MissingExtra
from plant_emulator.plant.params import PlantParams


def _trace(n: int = 400) -> Trace:
    t = np.arange(n) * 1e-3
    u = np.sin(t)
    u[200:] = math.nan  # the controller latched a fault at tick 200
    applied = np.where(np.isnan(u), 0.0, u)
    cols = {"t": t, "x": t * 0.02, "v": np.full(n, 0.02), "z": np.zeros(n), "xd": t * 0.02,
            "vd": np.full(n, 0.02), "u": u, "F": np.ones(n), "xd_nom": t * 0.02,
            "u_applied": applied, "b_hat": np.full(n, 0.41), "alpha0_hat": np.full(n, 0.9),
            "alpha1_hat": np.full(n, 0.55)}
    return Trace(1e-3, cols)


def _lines(ax) -> dict[str, object]:  # type: ignore[no-untyped-def]
    return {line.get_label(): line for line in ax.get_lines()}


def test_estimates_have_units_and_the_plants_values() -> None:
    fig = trace_figure(_trace(), truth=PlantParams())
    ax_th = fig.axes[3]
    labels = _lines(ax_th)
    assert {"plant b", "plant alpha0", "plant alpha1"} <= set(labels)
    assert labels["plant alpha0"].get_ydata()[0] == 1.0  # type: ignore[attr-defined]
    assert "[N s/m]" in ax_th.get_ylabel() and any("[N s/m]" in k for k in labels)


def test_a_hil_plot_shows_the_applied_force_late_ticks_and_faults() -> None:
    fig = trace_figure(_trace(), hil=HilMarks(late_ticks=(10, 11), faults=((200, "fault"),)))
    force = _lines(fig.axes[2])
    applied = force["force applied by the drive"].get_ydata()  # type: ignore[attr-defined]
    assert not np.isnan(applied).any()  # stays visible after the fault
    assert any(k == "late ticks (2)" for k in _lines(fig.axes[1]))
    for ax in fig.axes:
        assert any(line.get_xdata()[0] == 0.2 for line in ax.get_lines()  # the fault
                   if len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1])


def test_sweep_shows_both_errors_and_defines_drift(tmp_path) -> None:  # type: ignore[no-untyped-def]
    rows = [{"gamma": g, "pe_amplitude_m": a, "pe_hz": 2.0, "max_abs_error_m": 0.01,
             "rms_error_m": 0.01 + a, "stick_fraction": 0.0, "max_abs_force_n": 1.0,
             "estimate_drift": 0.001, "rms_error_cmd_m": 0.002} for g in (1.0, 10.0)
            for a in (0.0, 0.01)]
    table, image = write_sweep(rows, [1.0, 10.0], [0.0, 0.01], tmp_path, "t")
    header = table.read_text().splitlines()[0].split(",")
    assert "rms_error_cmd_m" in header and "rms_error_m" in header
    assert image.read_bytes()[:4] == b"\x89PNG"
    fig = sweep_figure(rows, [1.0, 10.0], [0.0, 0.01])
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert any("to the nominal" in s for s in titles)
    assert any("to the commanded" in s for s in titles)
    assert any("estimate drift" in s for s in titles)
    assert any(DRIFT_DEFINITION in text.get_text() for text in fig.texts)
    assert "theta_hat(T) - theta_hat(T/2)" in DRIFT_DEFINITION


def _overlaps(a, b) -> bool:  # type: ignore[no-untyped-def]
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_fault_labels_close_together_do_not_overlap() -> None:
    """Both nodes' faults a tick apart printed on top of each other."""
    marks = HilMarks(faults=((200, "controller FEEDBACK_STALE"),
                             (203, "drive SAFE_STOP command timeout")))
    fig = trace_figure(_trace(), hil=marks)
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    fig.canvas.draw()
    texts = [t for t in fig.axes[0].texts if "controller" in t.get_text()
             or "drive" in t.get_text()]
    shown = " ".join(t.get_text() for t in texts)
    assert "FEEDBACK_STALE (tick 200)" in shown and "SAFE_STOP" in shown
    boxes = [t.get_window_extent(renderer) for t in texts]
    assert all(not _overlaps(a, b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def test_a_figure_without_matplotlib_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingExtra, match=r"\[plot\] extra"):
        trace_figure(_trace())
