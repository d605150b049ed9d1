"""The chunks of a batch: the plan that cuts scenarios into chunks, one chunk's run, and
the progress over all chunks (what `controller.bench.batch` runs in processes here and
`controller.bench.cluster` on a Dask cluster).

Scenarios of one rate and duration that the batched loop takes
(`controller.bench.batched_loop`: pid, static, adaptive and observer in float arithmetic)
run together, up to `chunk_size` a chunk; any other (the fixed-point twin) is a chunk of
its own, run one by one (`controller.bench.scenario.run_scenario`). A scenario's result
does not depend on its chunk, so the results are the same, bit for bit, however the work
is cut; only the summary, the estimate drift and the final estimates travel back, not
the trace.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from controller.bench.batched_loop import BatchResult, run_batched_loop, unbatched
from controller.bench.metrics import ESTIMATES, estimate_drift
from controller.bench.scenario import Scenario, run_scenario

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


class Progress:
    """Scenarios done over all chunks, from each chunk's own share done; `report` gives
    the share of all scenarios to `sink`."""

    def __init__(self, chunks: Sequence[Chunk], total: int,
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
