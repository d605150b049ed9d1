"""Gain and p.e. sweeps of the adaptive compensator: grid, table and heat maps."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from controller.analysis.plots import new_figure, save_figure
from controller.bench.batch import run_batch
from controller.bench.scenario import Scenario
from controller.law.reference import Tone
from controller.runtime.records import write_csv

SWEEP_COLUMNS = ("gamma", "pe_amplitude_m", "pe_hz", "max_abs_error_m", "rms_error_m",
                 "stick_fraction", "max_abs_force_n", "estimate_drift")


def sweep_grid(base: Scenario, gammas: list[float], amplitudes: list[float], pe_hz: float
               ) -> list[Scenario]:
    """One scenario per (gamma, p.e. amplitude); amplitude 0 means no p.e."""
    grid = []
    for g in gammas:
        params = dataclasses.replace(base.params, gamma=g)
        for a in amplitudes:
            pe = (Tone(a, pe_hz),) if a > 0 else ()
            grid.append(dataclasses.replace(base, params=params, pe=pe))
    return grid


def run_sweep(base: Scenario, gammas: list[float], amplitudes: list[float], pe_hz: float,
              workers: int | None = None) -> list[dict[str, float]]:
    """Rows of SWEEP_COLUMNS, gamma-major."""
    scenarios = sweep_grid(base, gammas, amplitudes, pe_hz)
    results = run_batch(scenarios, workers)
    rows = []
    for s, r in zip(scenarios, results, strict=True):
        m = r.summary.metrics
        rows.append({"gamma": s.params.gamma,
                     "pe_amplitude_m": s.pe[0].amplitude if s.pe else 0.0, "pe_hz": pe_hz,
                     "max_abs_error_m": m.max_abs_error_m, "rms_error_m": m.rms_error_m,
                     "stick_fraction": m.stick_fraction, "max_abs_force_n": m.max_abs_force_n,
                     "estimate_drift": r.estimate_drift})
    return rows


def write_sweep(rows: list[dict[str, float]], gammas: list[float], amplitudes: list[float],
                out_dir: Path, title: str) -> tuple[Path, Path]:
    """sweep.csv and sweep.png (heat maps of rms error and estimate drift)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = write_csv(out_dir / "sweep.csv", SWEEP_COLUMNS,
                      ([r[c] for c in SWEEP_COLUMNS] for r in rows))
    shape = (len(gammas), len(amplitudes))
    rms = np.array([r["rms_error_m"] for r in rows]).reshape(shape) * 100.0
    drift = np.array([r["estimate_drift"] for r in rows]).reshape(shape)
    fig = new_figure(11, 4.5)
    for ax, data, label in ((fig.add_subplot(1, 2, 1), rms, "rms tracking error [cm]"),
                            (fig.add_subplot(1, 2, 2), drift, "estimate drift (2nd half)")):
        im = ax.imshow(data, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(amplitudes)), [f"{100 * a:g}" for a in amplitudes])
        ax.set_yticks(range(len(gammas)), [f"{g:g}" for g in gammas])
        ax.set_xlabel("p.e. amplitude [cm]")
        ax.set_ylabel("adaptation gain gamma")
        ax.set_title(label)
        for i in range(shape[0]):
            for j in range(shape[1]):
                ax.text(j, i, f"{data[i, j]:.3g}", ha="center", va="center", color="w",
                        fontsize=8)
        fig.colorbar(im, ax=ax)
    return table, save_figure(fig, out_dir / "sweep.png", title)
