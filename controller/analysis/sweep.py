"""Gain and p.e. sweeps of the adaptive compensator: grid, table and heat maps."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from controller.analysis.plots import new_figure, save_figure
from controller.bench.batch import run_batch
from controller.bench.chunks import DEFAULT_CHUNK
from controller.bench.scenario import Scenario
from controller.law.reference import Tone
from controller.runtime.records import write_csv

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from controller.bench.cluster import Cluster

SWEEP_COLUMNS = ("gamma", "pe_amplitude_m", "pe_hz", "max_abs_error_m", "rms_error_m",
                 "stick_fraction", "max_abs_force_n", "estimate_drift", "rms_error_cmd_m")
DRIFT_DEFINITION = ("estimate drift = |theta_hat(T) - theta_hat(T/2)| / |theta_hat(T/2)|, "
                    "the change of [b, alpha0, alpha1] over the second half")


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
              workers: int | None = None, progress: Callable[[float], None] | None = None,
              cluster: Cluster | None = None, chunk_size: int | None = None
              ) -> list[dict[str, float]]:
    """Rows of SWEEP_COLUMNS, gamma-major (batched: `controller.bench.batch.run_batch`)."""
    scenarios = sweep_grid(base, gammas, amplitudes, pe_hz)
    results = run_batch(scenarios, workers, progress, chunk_size=chunk_size or DEFAULT_CHUNK,
                        cluster=cluster)
    rows = []
    for s, r in zip(scenarios, results, strict=True):
        m = r.summary.metrics
        rows.append({"gamma": s.params.gamma,
                     "pe_amplitude_m": s.pe[0].amplitude if s.pe else 0.0, "pe_hz": pe_hz,
                     "max_abs_error_m": m.max_abs_error_m, "rms_error_m": m.rms_error_m,
                     "stick_fraction": m.stick_fraction, "max_abs_force_n": m.max_abs_force_n,
                     "estimate_drift": r.estimate_drift, "rms_error_cmd_m": m.rms_error_cmd_m})
    return rows


def write_sweep(rows: list[dict[str, float]], gammas: list[float], amplitudes: list[float],
                out_dir: Path, title: str) -> tuple[Path, Path]:
    """sweep.csv and sweep.png: heat maps of the rms error to the nominal trajectory (the
    thesis' figure; it counts the p.e. oscillation as error), to the commanded one (p.e.
    included: how well the loop follows what it is asked) and of the estimate drift."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table = write_csv(out_dir / "sweep.csv", SWEEP_COLUMNS,
                      ([r[c] for c in SWEEP_COLUMNS] for r in rows))
    return table, save_figure(sweep_figure(rows, gammas, amplitudes), out_dir / "sweep.png",
                              title)


def sweep_figure(rows: list[dict[str, float]], gammas: list[float], amplitudes: list[float]
                 ) -> Figure:
    """The three heat maps over gamma x p.e. amplitude, drift defined in the caption."""
    shape = (len(gammas), len(amplitudes))
    rms = np.array([r["rms_error_m"] for r in rows]).reshape(shape) * 100.0
    rms_cmd = np.array([r["rms_error_cmd_m"] for r in rows]).reshape(shape) * 100.0
    drift = np.array([r["estimate_drift"] for r in rows]).reshape(shape)
    fig = new_figure(16, 4.8)
    panels = ((rms, "rms error to the nominal trajectory [cm]\n(p.e. counts as error)"),
              (rms_cmd, "rms error to the commanded trajectory [cm]\n(nominal + p.e.)"),
              (drift, "estimate drift, 2nd half\n(see caption)"))
    for panel, (data, label) in enumerate(panels):
        ax = fig.add_subplot(1, 3, panel + 1)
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
    fig.text(0.5, 0.005, DRIFT_DEFINITION + "; errors over the second half", ha="center",
             fontsize="small")
    return fig
