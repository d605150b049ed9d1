"""Platform-stall sentinel: tells deadline misses the loop caused from those the machine
caused (a hypervisor descheduling the VM, an SMI, a frozen vCPU).

``python -m controller.bench.stall_sentinel --cpu N --rt-priority 99 --out gaps.csv`` sleeps on
an absolute schedule (period `period`, as cyclictest does) pinned to CPU N at a
SCHED_FIFO priority above the HIL nodes', until SIGTERM. A wake-up later than
`threshold` after its due instant is a *gap*: over [due, wake] no task of lower priority
could have run on that CPU either, since the sentinel was runnable and outranks them.
The measured gap is a lower bound of the stall (a stall that begins just after a wake
shows up to one period shorter), so attribution errs towards blaming the loop.

`attribute_misses` then splits the drive's late ticks. Tick k's window is
[t_k, t_k+1): FEEDBACK(k) goes out at t_k, its FORCE_CMD must arrive before t_k+1. A late
tick is a *platform* miss when, for at least `min_overlap` of its window, every CPU the
nodes may run on was in a gap at once; every other late tick is a *loop* miss. Timing
budgets apply to loop misses; the platform ones are reported beside them, never dropped.
Without a sentinel outranking the nodes (not root, or the nodes at the top priority) no
miss can be attributed and all count as loop misses.

The split is certain only one way: a stall of every CPU at once holds every task. A stall
of one CPU (a hypervisor descheduling one vCPU) holds the node that was on it, and the
guest cannot move a task off a vCPU that is not running, but which node was where is not
recorded, so such a tick stays the loop's. What the platform did over the run is counted
apart instead, as cyclictest counts it: the *disturbed* cycles, those whose window holds a
gap of some CPU's sentinel. `loop_budget` judges the loop's misses against that count,
measured in the same run (a test's budget on a noisy machine is the platform's own rate,
not a fixed share the quiet machine that wrote the test happened to give).

Opt-in (``friction-hil hil --sentinel``; the real-time HIL test uses it): the sentinels'
own wake-ups perturb a fast loop (`SentinelConfig.for_rate`), so benchmark figures are
taken without them.
"""

from __future__ import annotations

import bisect
import gc
import itertools
import math
import os
import resource
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from controller.runtime import realtime
from controller.runtime.records import atomic_write_text, read_csv, write_csv, write_json

# stdlib (and the stdlib-only runtime) only: the sentinel process must start fast (Python
# is ~20x slower in the guest)
now_ns = time.perf_counter_ns  # the clock of controller.runtime.timing and the nodes' records

GAP_COLUMNS = ("due_ns", "wake_ns")
MIN_OVERLAP = 0.5  # share of a tick's window that must be stalled to excuse its miss
MAX_CPUS = 8  # one sentinel process per CPU; beyond this, no attribution
PRIORITY = 99


@dataclass(frozen=True)
class SentinelConfig:
    period_ns: int
    threshold_ns: int

    def __post_init__(self) -> None:
        if self.threshold_ns <= 0 or self.period_ns <= 0:
            raise ValueError(f"period and threshold must be > 0: {self}")

    @classmethod
    def for_rate(cls, rate_hz: float) -> SentinelConfig:
        """Period P/8 clamped to [2, 5] ms, threshold half of it (P: loop period).

        Not shorter: each wake preempts the nodes. With a 1 kHz loop on this 2-CPU VM the
        sentinels at 0.5 ms raised the misses from 0.36 to 0.73 % and p99 turnaround from
        220 to 323 us; at 2 ms still 0.33 -> 0.70 %, p99 225 -> 258 us. A longer period
        only makes the attribution more conservative."""
        period = min(5_000_000, max(2_000_000, round(1e9 / rate_hz / 8)))
        return cls(period, period // 2)


class Stop(BaseException):
    """SIGTERM / SIGINT: end the loop, write the record (a BaseException, as
    `controller.runtime.process.Stop`)."""


def _stop(signum: int, _frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise Stop(signum)


def sentinel_loop(cfg: SentinelConfig) -> tuple[list[tuple[int, int]], list[int]]:
    """Sleep to each due instant until `Stop`; returns (gaps, every wake's lateness)."""
    gaps: list[tuple[int, int]] = []
    lateness: list[int] = []
    due = now_ns() + cfg.period_ns
    try:
        while True:
            left = due - now_ns()
            if left > 0:
                time.sleep(left / 1e9)
            wake = now_ns()
            late = wake - due
            lateness.append(late)
            if late > cfg.threshold_ns:
                gaps.append((due, wake))
            due += cfg.period_ns
            if due <= wake:  # missed whole periods: the gap covers them; no catch-up
                due += ((wake - due) // cfg.period_ns + 1) * cfg.period_ns
    except Stop:
        pass
    return gaps, lateness


# ------------------------------------------------------------------ attribution


def stalled_intervals(per_cpu: Sequence[Sequence[tuple[int, int]]]) -> list[tuple[int, int]]:
    """Intervals when every CPU's sentinel was in a gap (intersection over CPUs)."""
    if not per_cpu:
        return []
    common = sorted((int(a), int(b)) for a, b in per_cpu[0] if b > a)
    for gaps in per_cpu[1:]:
        other = sorted((int(a), int(b)) for a, b in gaps if b > a)
        out, i, j = [], 0, 0
        while i < len(common) and j < len(other):
            lo = max(common[i][0], other[j][0])
            hi = min(common[i][1], other[j][1])
            if hi > lo:
                out.append((lo, hi))
            if common[i][1] < other[j][1]:
                i += 1
            else:
                j += 1
        common = out
    return common


def stalled_ns(intervals: Sequence[tuple[int, int]], lo: int, hi: int) -> int:
    """Total length of the stalled intervals inside [lo, hi)."""
    return sum(max(0, min(b, hi) - max(a, lo)) for a, b in intervals)


@dataclass(frozen=True)
class Attribution:
    """The late ticks split into those the platform caused and those the loop did."""

    available: bool
    platform: tuple[int, ...]
    loop: tuple[int, ...]
    reason: str = ""
    disturbed: tuple[int, ...] = ()  # ticks whose window holds a gap of some CPU

    def to_json(self) -> dict[str, object]:
        return {"available": self.available, "reason": self.reason,
                "platform_misses": len(self.platform), "loop_misses": len(self.loop),
                "disturbed_cycles": len(self.disturbed),
                "platform_ticks": list(self.platform[:1000]),
                "loop_ticks": list(self.loop[:1000]),
                "disturbed_ticks": list(self.disturbed[:1000])}


def loop_budget(share: float, cycles: int, disturbed_cycles: int) -> int:
    """The loop misses a timing test allows: `share` of `cycles` (what the loop may miss
    on a quiet platform) plus one per disturbed cycle (`Attribution.disturbed`: a cycle
    in which some CPU's sentinel, at the top priority, was itself late past its
    threshold). Each disturbed cycle can cost the loop one miss, never more than one."""
    return math.floor(share * cycles) + disturbed_cycles


def attribute_misses(late_ticks: Sequence[int], due_ns: Sequence[int], period_ns: int,
                     intervals: Sequence[tuple[int, int]],
                     min_overlap: float = MIN_OVERLAP) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(platform, loop) late ticks; `due_ns[k]` is t_k, `intervals` the stalled ones."""
    platform, loop = [], []
    need = min_overlap * period_ns
    for k in late_ticks:
        t_k = int(due_ns[k])
        (platform if stalled_ns(intervals, t_k, t_k + period_ns) >= need else loop).append(k)
    return tuple(platform), tuple(loop)


def disturbed_ticks(due_ns: Sequence[int], period_ns: int,
                    per_cpu: Sequence[Sequence[tuple[int, int]]]) -> tuple[int, ...]:
    """The ticks k whose window [t_k, t_k + period) overlaps a gap of any CPU's sentinel
    (`due_ns[k]` is t_k)."""
    gaps = sorted((int(a), int(b)) for g in per_cpu for a, b in g if b > a)
    if not gaps:
        return ()
    starts = [a for a, _ in gaps]
    ends = list(itertools.accumulate((b for _, b in gaps), max))  # running max of ends
    out = []
    for k, t in enumerate(due_ns):
        lo, hi = int(t), int(t) + period_ns
        i = bisect.bisect_left(starts, hi)  # gaps[:i] start before the window ends
        if i and ends[i - 1] > lo:  # and one of them ends after it begins
            out.append(k)
    return tuple(out)


def write_gaps(path: Path, gaps: Sequence[tuple[int, int]]) -> None:
    write_csv(path, GAP_COLUMNS, gaps)


def read_gaps(path: Path) -> list[tuple[int, int]]:
    header, rows = read_csv(path)
    if tuple(header) != GAP_COLUMNS:
        raise ValueError(f"{path}: not a sentinel gap record (header {header})")
    return [(int(a), int(b)) for a, b in rows]


def percentiles_us(values_ns: Sequence[int]) -> dict[str, float | None]:
    """p50 / p99 / p99.9 / max (nearest rank) in us; None for an empty sample."""
    v = sorted(values_ns)
    if not v:
        return dict.fromkeys(("p50", "p99", "p99_9", "max"))

    def rank(q: float) -> float:
        return v[min(len(v) - 1, max(0, -(-int(q * len(v)) // 1000) - 1))] / 1e3

    return {"p50": rank(500), "p99": rank(990), "p99_9": rank(999), "max": v[-1] / 1e3}


def tune(cpu: int | None, priority: int) -> int:
    """Pin, raise to SCHED_FIFO `priority` and lock memory as cyclictest -m does, so a page
    fault of its own is never taken for a platform stall (best effort); returns the
    priority got."""
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as exc:
            print(f"stall_sentinel: cannot pin to CPU {cpu}: {exc}", file=sys.stderr)
    try:
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        print(f"stall_sentinel: cannot set SCHED_FIFO {priority}: {exc}", file=sys.stderr)
    if priority > 0:
        failed = realtime.mlockall()
        if failed:
            print(f"stall_sentinel: memory not locked: {failed}", file=sys.stderr)
    return os.sched_getparam(0).sched_priority if os.sched_getscheduler(0) == os.SCHED_FIFO \
        else 0


def run_sentinel(cfg: SentinelConfig, cpu: int | None, priority: int, out: Path,
                 summary: Path | None = None, ready: Path | None = None) -> None:
    """Pin, raise, run `sentinel_loop` until SIGTERM / SIGINT, write the gaps (CSV) and a
    summary (JSON)."""
    got = tune(cpu, priority)
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    t0 = time.monotonic()
    if ready:
        atomic_write_text(ready, "ready\n")
    gc.disable()
    gaps, lateness = sentinel_loop(cfg)
    wall = time.monotonic() - t0
    write_gaps(out, gaps)
    if summary:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        lengths = [b - a for a, b in gaps]
        write_json(summary, {
            "cpu": cpu, "rt_priority": got, "memory_locked": realtime.memory_locked(),
            "period_us": cfg.period_ns / 1e3,
            "threshold_us": cfg.threshold_ns / 1e3, "wall_s": wall, "wakes": len(lateness),
            "lateness_us": percentiles_us(lateness),
            "gaps": len(gaps), "gap_ms_total": sum(lengths) / 1e6,
            "gap_ms_max": max(lengths, default=0) / 1e6,
            "cpu_user_s": usage.ru_utime, "cpu_sys_s": usage.ru_stime})
