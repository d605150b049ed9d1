"""Many closed-loop scenarios at once (gain and p.e. sweeps, Monte-Carlo studies).

The scenarios are cut into chunks: scenarios of one rate and duration that the batched
loop takes (`controller.bench.batched`: pid, static, adaptive and observer in float
arithmetic) run together, up to `chunk_size` a chunk; any other (the fixed-point twin)
is a chunk of its own, run one by one (`controller.bench.scenario.run_scenario`). Chunks
run in this process, over `workers` processes, or on a Dask cluster
(`controller.bench.cluster`). A scenario's result does not depend on its chunk, so the
results are the same, bit for bit, however the work is cut and wherever it runs; only
the summary, the estimate drift and the final estimates travel back, not the trace.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from queue import Empty
from typing import TYPE_CHECKING, Any

from controller.bench.batched import BatchResult, run_batched_loop, unbatched
from controller.bench.metrics import ESTIMATES, estimate_drift
from controller.bench.scenario import Scenario, run_scenario

if TYPE_CHECKING:
    from controller.bench.cluster import Cluster

__all__ = ["DEFAULT_CHUNK", "BatchResult", "Chunk", "one_by_one_note", "plan_chunks",
           "run_batch", "run_chunk", "run_one"]

DEFAULT_CHUNK = 1024  # scenarios a chunk at most (the batched loop's best rate is N ~ 1k)


@dataclass(frozen=True)
class Chunk:
    """Scenarios run together: their places in the input, and whether batched."""

    indices: tuple[int, ...]
    scenarios: tuple[Scenario, ...]
    batched: bool


def plan_chunks(items: Sequence[Scenario], chunk_size: int = DEFAULT_CHUNK,
                parts: int = 1) -> list[Chunk]:
    """Chunks of at most `chunk_size` scenarios, each group of one rate and duration cut
    into at least `parts` chunks where it has that many (so every worker gets some)."""
    if chunk_size < 1:
        raise ValueError(f"chunk size must be >= 1, got {chunk_size!r}")
    groups: dict[tuple[float, int], list[int]] = {}
    chunks: list[Chunk] = []
    for i, s in enumerate(items):
        if unbatched(s) is None:
            groups.setdefault((s.control.dt, s.n_steps), []).append(i)
        else:
            chunks.append(Chunk((i,), (s,), False))
    for idx in groups.values():
        size = min(chunk_size, max(1, math.ceil(len(idx) / max(parts, 1))))
        for a in range(0, len(idx), size):
            part = tuple(idx[a:a + size])
            chunks.append(Chunk(part, tuple(items[i] for i in part), True))
    return sorted(chunks, key=lambda c: c.indices[0])


def one_by_one_note(items: Sequence[Scenario]) -> str | None:
    """A line saying which scenarios the batch runs one by one and why (None: none)."""
    reasons: dict[str, int] = {}
    for s in items:
        why = unbatched(s)
        if why is not None:
            reasons[why] = reasons.get(why, 0) + 1
    if not reasons:
        return None
    return "; ".join(f"{n} of {len(items)} scenario(s) run one by one, not batched: {why}"
                     for why, n in reasons.items())


def run_one(scenario: Scenario) -> BatchResult:
    """One scenario run one by one (`run_scenario`), as a `BatchResult`."""
    try:
        trace, summary = run_scenario(scenario)
    except FloatingPointError as exc:
        return BatchResult(None, float("nan"), error=str(exc))
    finals = {name: float(trace[name][-1]) for name in ESTIMATES if name in trace.columns}
    return BatchResult(summary, estimate_drift(trace), finals)


def run_chunk(scenarios: Sequence[Scenario], batched: bool,
              progress: Callable[[float], None] | None = None) -> list[BatchResult]:
    """The results of one chunk (what a worker process or a Dask worker runs)."""
    if batched:
        return run_batched_loop(scenarios, progress=progress)[0]
    out = []
    for i, s in enumerate(scenarios):
        out.append(run_one(s))
        if progress is not None:
            progress((i + 1) / len(scenarios))
    return out


def run_batch(scenarios: Iterable[Scenario], workers: int | None = None,
              progress: Callable[[float], None] | None = None,
              chunk_size: int = DEFAULT_CHUNK, cluster: Cluster | None = None,
              strict: bool = True) -> list[BatchResult]:
    """Results of all scenarios, in order. `workers` processes (default: all cores) or,
    given a `cluster`, its Dask workers; `progress` gets the share of scenarios done.
    `strict`: a scenario whose plant diverged raises FloatingPointError (else its result
    carries the `error`)."""
    items = list(scenarios)
    if not items:
        return []
    if cluster is not None:
        chunks = plan_chunks(items, chunk_size, parts=2 * cluster.n_workers)
        per_chunk = cluster.run_chunks(chunks, _Progress(chunks, len(items), progress))
    else:
        n = workers or os.cpu_count() or 1
        chunks = plan_chunks(items, chunk_size, parts=n)
        per_chunk = _run_local(chunks, n, _Progress(chunks, len(items), progress))
    results: list[BatchResult | None] = [None] * len(items)
    for chunk, res in zip(chunks, per_chunk, strict=True):
        for i, r in zip(chunk.indices, res, strict=True):
            results[i] = r
    out = [r for r in results if r is not None]
    if strict:
        for i, r in enumerate(out):
            if r.error:
                raise FloatingPointError(f"scenario {i}: {r.error}")
    return out


class _Progress:
    """Scenarios done over all chunks, from each chunk's own share done."""

    def __init__(self, chunks: list[Chunk], total: int,
                 sink: Callable[[float], None] | None) -> None:
        self.sizes = [len(c.indices) for c in chunks]
        self.done = [0.0] * len(chunks)
        self.total, self.sink = total, sink

    def chunk(self, i: int, share: float) -> None:
        self.done[i] = max(self.done[i], share)

    def report(self) -> None:
        if self.sink is not None:
            self.sink(sum(d * n for d, n in zip(self.done, self.sizes, strict=True))
                      / self.total)


_QUEUE: Any = None  # a worker process's progress queue (set by its initializer)


def _init_worker(queue: Any) -> None:
    global _QUEUE
    _QUEUE = queue


def _run_chunk_reporting(i: int, scenarios: tuple[Scenario, ...], batched: bool
                         ) -> list[BatchResult]:
    def report(share: float) -> None:
        if _QUEUE is not None:
            _QUEUE.put((i, share))
    return run_chunk(scenarios, batched, report)


def _run_local(chunks: list[Chunk], workers: int, progress: _Progress
               ) -> list[list[BatchResult]]:
    if workers <= 1 or len(chunks) <= 1:
        out = []
        for i, c in enumerate(chunks):
            def report(share: float, i: int = i) -> None:
                progress.chunk(i, share)
                progress.report()
            out.append(run_chunk(c.scenarios, c.batched, report))
        return out
    ctx = multiprocessing.get_context()
    queue = ctx.Queue()
    results: list[list[BatchResult] | None] = [None] * len(chunks)
    with ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=ctx,
                             initializer=_init_worker, initargs=(queue,)) as pool:
        futures: dict[Future[list[BatchResult]], int] = {
            pool.submit(_run_chunk_reporting, i, c.scenarios, c.batched): i
            for i, c in enumerate(chunks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            _drain(queue, progress)
            for fut in done:
                i = futures[fut]
                results[i] = fut.result()
                progress.chunk(i, 1.0)
            progress.report()
    return [r for r in results if r is not None]


def _drain(queue: Any, progress: _Progress) -> None:
    while True:
        try:
            i, share = queue.get_nowait()
        except Empty:
            return
        progress.chunk(i, share)
