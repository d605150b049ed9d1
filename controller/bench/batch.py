"""Many closed-loop scenarios at once (gain and p.e. sweeps, Monte-Carlo studies).

The scenarios are cut into chunks (`controller.bench.chunks`) that run in this process,
over `workers` processes, or on a Dask cluster (`controller.bench.cluster`). A scenario's
result does not depend on its chunk, so the results are the same, bit for bit, however
the work is cut and wherever it runs.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from queue import Empty
from typing import TYPE_CHECKING, Any

from controller.bench.batched_loop import BatchResult
from controller.bench.chunks import DEFAULT_CHUNK, Chunk, Progress, plan_chunks, run_chunk
from controller.bench.scenario import Scenario

if TYPE_CHECKING:
    from controller.bench.cluster import Cluster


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
        per_chunk = cluster.run_chunks(chunks, Progress(chunks, len(items), progress))
    else:
        n = workers or os.cpu_count() or 1
        chunks = plan_chunks(items, chunk_size, parts=n)
        per_chunk = _run_local(chunks, n, Progress(chunks, len(items), progress))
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


def _run_local(chunks: list[Chunk], workers: int, progress: Progress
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


def _drain(queue: Any, progress: Progress) -> None:
    while True:
        try:
            i, share = queue.get_nowait()
        except Empty:
            return
        progress.chunk(i, share)
