"""Many closed-loop scenarios at once, in parallel over cores (gain and p.e. sweeps).

Each worker runs whole scenarios (`controller.bench.scenario.run_scenario`); only the
summary, the estimate drift and the final estimates travel back, not the trace.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from controller.bench.metrics import ESTIMATES, estimate_drift
from controller.bench.scenario import Scenario, run_scenario
from controller.bench.summary import RunSummary


@dataclass(frozen=True)
class BatchResult:
    """One scenario's summary, its estimate drift (second half) and final estimates."""

    summary: RunSummary
    estimate_drift: float
    final_estimates: dict[str, float] = field(default_factory=dict)


def run_one(scenario: Scenario) -> BatchResult:
    """One scenario's `BatchResult` (the worker entry)."""
    trace, summary = run_scenario(scenario)
    finals = {name: float(trace[name][-1]) for name in ESTIMATES if name in trace.columns}
    return BatchResult(summary, estimate_drift(trace), finals)


def run_batch(scenarios: Iterable[Scenario], workers: int | None = None,
              progress: Callable[[float], None] | None = None) -> list[BatchResult]:
    """Results of all scenarios, in order; `workers` processes (default: all cores);
    `progress` gets the share of scenarios done."""
    items = list(scenarios)
    n = workers or os.cpu_count() or 1
    results: list[BatchResult | None] = [None] * len(items)
    if n <= 1 or len(items) <= 1:
        for i, s in enumerate(items):
            results[i] = run_one(s)
            if progress is not None:
                progress((i + 1) / len(items))
    else:
        with ProcessPoolExecutor(max_workers=min(n, len(items))) as pool:
            futures = {pool.submit(run_one, s): i for i, s in enumerate(items)}
            for done, fut in enumerate(as_completed(futures), start=1):
                results[futures[fut]] = fut.result()
                if progress is not None:
                    progress(done / len(items))
    return [r for r in results if r is not None]
