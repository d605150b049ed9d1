"""The files of a run: trace.csv, trace.png and summary.json (simulate, hil, baselines)."""

from __future__ import annotations

from pathlib import Path

from controller.analysis.plots import plot_trace
from controller.bench.closed_loop import Trace, write_trace_csv
from controller.bench.summary import HilSummary, RunSummary
from controller.runtime.records import write_json

OUTPUT_FILES = ("trace.csv", "trace.png", "summary.json")


def scenario_title(s: RunSummary) -> str:
    """One-line plot title from a summary."""
    title = f"{s.controller} controller, task {s.task}"
    if s.pe:
        tones = " + ".join(f"{100 * p.amplitude:g} cm @ {p.hz:g} Hz" for p in s.pe)
        title += f", p.e. {tones}"
    if s.variant != "nominal":
        title += f", plant {s.variant}"
    if s.overrides:
        title += ", " + ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                  for k, v in s.overrides.items())
    return title


def write_outputs(trace: Trace, summary: RunSummary | HilSummary, out_dir: str | Path,
                  title: str | None = None, plot: bool = True) -> dict[str, Path]:
    """Write trace.csv, trace.png (if `plot`) and summary.json into `out_dir` (created if
    needed); returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in OUTPUT_FILES if plot or name != "trace.png"}
    run = summary.run if isinstance(summary, HilSummary) else summary
    write_trace_csv(paths["trace.csv"], trace)
    if plot:
        plot_trace(trace, paths["trace.png"], title or scenario_title(run), run.plant_params)
    write_json(paths["summary.json"], summary)
    return paths
