"""`friction-hil pe`: p.e. level of a run's regression vector (definition 3.3.1) and the
section 4.6 design procedure evaluated for a baseline task."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controller.analysis.pe import gram_levels, section_4_6_report, why_infeasible
from controller.law.lyapunov import design
from controller.law.params import ControllerParams
from controller.law.reference import PersistentExcitation, Reference, Tone, task
from controller.runtime.records import read_float_columns
from plant_emulator.plant.params import PlantParams


def read_trace_columns(path: str | Path, names: tuple[str, ...] = ("t", "v")
                       ) -> dict[str, np.ndarray]:
    """Columns of a trace.csv written by `simulate` / `hil`: every row complete (a file cut
    mid-row, or one without its final line end, is an error, not partial data)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no trace file {str(p)!r}")
    with p.open("rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 1))
        if size and fh.read(1) != b"\n":
            raise ValueError(f"{p}: the last row has no line end (a cut file)")
    cols = read_float_columns(p)
    missing = [n for n in names if n not in cols]
    if missing:
        raise ValueError(f"{p}: trace lacks column(s) {', '.join(missing)} "
                         f"(has {', '.join(cols)})")
    return {n: np.asarray(cols[n], dtype=float) for n in names}


def pe_of_trace(t: np.ndarray, v: np.ndarray, delta0: float, eps0: float,
                params: ControllerParams) -> dict[str, object]:
    """Sliding-window p.e. levels of w(v) and the verdict min level >= eps0."""
    levels = gram_levels(t, v, delta0, params.v0, params.vc)
    verdict = levels.verdict(eps0)
    lv = levels.levels
    return {
        "window_s": delta0, "eps0": eps0, "windows": len(lv),
        "min_level": verdict.min_level, "median_level": float(np.median(lv)),
        "max_level": float(np.max(lv)),
        "t_of_min_level_s": float(levels.t_start[int(np.argmin(lv))]),
        "sufficiently_exciting": verdict.sufficiently_exciting,
    }


def design_report(task_name: str, tones: tuple[Tone, ...], params: ControllerParams,
                  plant: PlantParams, progress: Callable[[float], None] | None = None
                  ) -> dict[str, object]:
    """Theorem 4.6.1's computable quantities for one task (desired-trajectory bounds)."""
    ref = Reference(task(task_name), PersistentExcitation(tones))
    ts = np.arange(0.0, 60.0, 1e-3)
    samples = [ref.sample(float(t)) for t in ts]
    vd_max = max(abs(s.vd) for s in samples)
    ad_max = max(abs(s.ad) for s in samples)
    d = design(params.kp, params.kd, params.ki, params.q_diag, params.mass)
    r = section_4_6_report(d, plant.alpha0, plant.alpha1, plant.sigma0, plant.sigma1,
                           params.v0, params.vc, v_d_max=vd_max, v_max=vd_max,
                           vdot_max=ad_max, progress=progress)
    out: dict[str, object] = {"task": task_name, "vd_max": vd_max, "ad_max": ad_max,
                              "feasible": r.feasible,
                              "why_infeasible": why_infeasible(r, params.v0)}
    for f in dataclasses.fields(r):
        value = getattr(r, f.name)
        if dataclasses.is_dataclass(value):
            out.update({f"{f.name}.{k}": v for k, v in dataclasses.asdict(value).items()})
        else:
            out[f.name] = value
    return {k: (float(v) if isinstance(v, float | np.floating) and math.isfinite(v) else v)
            for k, v in out.items()}
