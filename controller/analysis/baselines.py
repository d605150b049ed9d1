"""PID baselines: the thesis' chapter 2 figures 2-7, 2-8, 2-9 reproduced offline.

    friction-hil baselines --out DIR   (make baselines)

Runs tasks 1 (ramp, 50 s), 2 (sine, 50 s) and 3 (step, 100 s) under PID alone, writes
DIR/<task>/{trace.csv, trace.png, summary.json} and prints one row per task beside what
the thesis reports.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from controller.analysis.outputs import write_outputs
from controller.bench.scenario import Scenario, run_scenario
from controller.bench.summary import RunSummary


@dataclass(frozen=True)
class Baseline:
    """One thesis figure: task, simulated duration and what the thesis shows."""

    task: str
    duration: float
    figure: str
    caption: str
    thesis: str


BASELINES = (
    Baseline("ramp", 50.0, "2-7", "task 1, xd = 0.02 t", "stick-slip, errors >= 5 cm"),
    Baseline("sine", 50.0, "2-8", "task 2, xd = 0.05 sin(0.5 t)", "stuck, error ~5 cm"),
    Baseline("step", 100.0, "2-9", "task 3, unit step", "hunting, ~6.5 cm amplitude"),
)

HEADER = (f"{'task':<5} {'T [s]':>6} {'max|e| cm':>9} {'rms cm':>7} {'stick':>6} "
          f"{'max|u| N':>8}   thesis (PID alone)")


def row(b: Baseline, summary: RunSummary) -> str:
    """One table row: metrics over the second half of the run, then the thesis figure."""
    m = summary.metrics
    return (f"{b.task:<5} {b.duration:>6.0f} {100 * m.max_abs_error_m:>9.2f} "
            f"{100 * m.rms_error_m:>7.2f} {m.stick_fraction:>6.2f} "
            f"{m.max_abs_force_n:>8.2f}   fig {b.figure}: {b.thesis}")


def run_baselines(out_dir: str | Path, rate_hz: float = 1000.0) -> list[RunSummary]:
    """Run the three baselines, write their outputs and print the table; returns summaries."""
    out = Path(out_dir)
    print(HEADER)
    summaries = []
    start = time.perf_counter()
    for b in BASELINES:
        scenario = Scenario(task=b.task, controller="pid", duration=b.duration, rate_hz=rate_hz)
        trace, summary = run_scenario(scenario)
        title = f"PID control, {b.caption} (thesis figure {b.figure})"
        write_outputs(trace, summary, out / b.task, title=title)
        print(row(b, summary), flush=True)
        summaries.append(summary)
    print(f"(metrics over the second half of each run; outputs in {out}/<task>/; "
          f"{time.perf_counter() - start:.1f} s)")
    return summaries
