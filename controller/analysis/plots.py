"""Trace figures laid out like the thesis' chapter 2 / 5 plots (Agg, no display needed).

Panels on a shared time axis: (1) position, actual vs desired (nominal, and with p.e. when
present), (2) tracking error xd_nom - x, (3) control force u and friction F (and the
compensator's estimate f_hat when the trace has it), and (4) the parameter estimates
theta_hat when the trace has them (chapter 5 figures). `plot_hysteresis` draws friction and
its estimate against velocity (fig. 5-5). matplotlib (the ``[plot]`` extra) is imported
by `new_figure`, when a figure is drawn.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from controller.bench.closed_loop import Trace
from controller.bench.extras import require
from controller.bench.summary import HilSummary
from plant_emulator.plant.params import PlantParams

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIGSIZE = (10.0, 8.0)
DPI = 120
ESTIMATES = (("b_hat", r"$\hat b$ [N s/m]", "b"),
             ("alpha0_hat", r"$\hat\alpha_0$ [N]", "alpha0"),
             ("alpha1_hat", r"$\hat\alpha_1$ [N]", "alpha1"))


def plot_trace(trace: Trace, path: str | Path, title: str = "",
               truth: PlantParams | None = None, hil: HilMarks | None = None) -> Path:
    """Render `trace` to a PNG at `path` (10 x 8 in, 120 dpi); returns the path."""
    return save_figure(trace_figure(trace, truth, hil), path, title)


def trace_figure(trace: Trace, truth: PlantParams | None = None,
                 hil: HilMarks | None = None) -> Figure:
    """The trace's panels. `truth`: the plant's parameters, drawn as dashed lines in the
    estimates panel (the values the estimates would reach if the plant were the
    estimator's model). `hil`: the force the drive applied, its late ticks and the faults
    of a HIL run."""
    t = trace["t"]
    x, xd, xd_nom = trace["x"], trace["xd"], trace["xd_nom"]
    has_theta = all(name in trace.columns for name, _, _ in ESTIMATES)
    fig = new_figure(FIGSIZE[0], FIGSIZE[1] * (4 / 3 if has_theta else 1.0))
    axes = fig.subplots(4 if has_theta else 3, 1, sharex=True)
    ax_x, ax_e, ax_u = axes[:3]

    ax_x.plot(t, xd_nom, "--", color="tab:gray", lw=1.2, label="desired")
    if not np.array_equal(xd, xd_nom):
        ax_x.plot(t, xd, color="tab:green", lw=0.6, alpha=0.7, label="desired + p.e.")
    ax_x.plot(t, x, color="tab:blue", lw=1.0, label="actual")
    ax_x.set_ylabel("position [m]")
    ax_x.legend(loc="best", fontsize="small")

    ax_e.plot(t, 100.0 * (xd_nom - x), color="tab:red", lw=1.0)
    ax_e.axhline(0.0, color="black", lw=0.5)
    ax_e.set_ylabel("error $x_d - x$ [cm]")

    if hil is None:
        ax_u.plot(t, trace["u"], color="tab:blue", lw=1.6, label="control u")
    else:
        ax_u.plot(t, trace["u_applied"], color="tab:blue", lw=1.6,
                  label="force applied by the drive")
        ax_u.plot(t, trace["u"], "--", color="tab:cyan", lw=0.8,
                  label="computed u (NaN while faulted)")
    ax_u.plot(t, trace["F"], color="tab:orange", lw=0.8, label="friction F")
    if "f_hat" in trace.columns:
        ax_u.plot(t, trace["f_hat"], "--", color="tab:purple", lw=0.8, label=r"estimate $\hat F$")
    ax_u.set_ylabel("force [N]")
    ax_u.legend(loc="best", fontsize="small")
    if has_theta:
        ax_th = axes[3]
        for (name, label, field_name), color in zip(ESTIMATES, ("tab:blue", "tab:orange",
                                                               "tab:green"), strict=True):
            ax_th.plot(t, trace[name], lw=1.0, color=color, label=label)
            if truth is not None:
                ax_th.axhline(getattr(truth, field_name), ls="--", lw=0.8, color=color,
                              label=f"plant {field_name}")
        ax_th.set_ylabel("estimates [N s/m], [N]")
        ax_th.legend(loc="best", fontsize="x-small", ncol=3)
    if hil is not None:
        for ax in axes:
            for k, _what in hil.faults:
                ax.axvline(k * trace.dt, color="tab:red", lw=1.0, alpha=0.8)
        span = (len(t) + 1) * trace.dt
        for at, what in fault_labels(hil.faults, trace.dt, span):
            axes[0].annotate(what, (at, 1.0), xycoords=("data", "axes fraction"),
                             fontsize="x-small", color="tab:red", rotation=90, va="top",
                             ha="right")
        if len(hil.late_ticks):
            ax_e.plot(np.asarray(hil.late_ticks) * trace.dt,
                      np.full(len(hil.late_ticks), ax_e.get_ylim()[0]), "|", color="tab:red",
                      ms=8, label=f"late ticks ({len(hil.late_ticks)})")
            ax_e.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time [s]")

    for ax in axes:
        ax.grid(True, alpha=0.3)
    ax_u.set_xlim(t[0], t[-1] + trace.dt)
    return fig


def fault_labels(faults: tuple[tuple[int, str], ...], dt: float, span: float,
                 min_gap: float = 0.03) -> list[tuple[float, str]]:
    """The faults' labels as (time, text): faults closer than `min_gap` of the time `span`
    share one label, one line each (rotated, the lines stand side by side, not on top)."""
    labels: list[tuple[float, list[str]]] = []
    for k, what in sorted(faults):
        at = k * dt
        if labels and at - labels[-1][0] < min_gap * span:
            labels[-1][1].append(f"{what} (tick {k})")
        else:
            labels.append((at, [f"{what} (tick {k})"]))
    return [(at, "\n".join(lines)) for at, lines in labels]


@dataclass(frozen=True)
class HilMarks:
    """What a HIL trace plot marks: late ticks and faults (tick, what)."""

    late_ticks: tuple[int, ...] = ()
    faults: tuple[tuple[int, str], ...] = ()


def plot_hil_trace(trace: Trace, path: str | Path, title: str, drive: dict[str, np.ndarray],
                   summary: HilSummary) -> Path:
    """A HIL run's trace.png: the force the drive applied (and the computed one), late
    ticks and the faults of both nodes marked, estimates against the plant's values."""
    late = tuple(int(k) for k in drive["tick"][drive["late"] > 0])
    faults = [(ev.tick, f"controller {ev.fault}") for ev in summary.faults.controller]
    if summary.faults.drive is not None:
        sto = summary.faults.drive
        faults.append((sto.tick, f"drive SAFE_STOP {sto.reason}"))
    return plot_trace(trace, path, title, summary.run.plant_params,
                      HilMarks(late, tuple(faults)))


def save_figure(fig: Figure, path: str | Path, title: str = "") -> Path:
    """Title (if any), tight layout, write the PNG; returns the path."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    tmp = out.with_name(f".{out.name}.tmp")
    try:  # written beside and renamed over: a reader never sees half a PNG
        fig.savefig(tmp, format="png")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def new_figure(width: float, height: float) -> Figure:
    """A figure on the Agg canvas, without touching pyplot's global backend. Raises
    MissingExtra without matplotlib."""
    require("plot")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def plot_hysteresis(trace: Trace, path: str | Path, title: str = "",
                    t_from: float = 0.0) -> Path:
    """Friction F and its estimate f_hat against velocity from `t_from` on (fig. 5-5)."""
    keep = trace["t"] >= t_from
    v = trace["v"][keep]
    fig = new_figure(7.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(v, trace["F"][keep], color="tab:orange", lw=0.7, label="friction F")
    if "f_hat" in trace.columns:
        ax.plot(v, trace["f_hat"][keep], color="tab:purple", lw=0.7, alpha=0.8,
                label=r"estimate $\hat F$")
    ax.set_xlabel("velocity [m/s]")
    ax.set_ylabel("force [N]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return save_figure(fig, path)
