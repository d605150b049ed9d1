"""Cycle timing: an absolute tick schedule, wake-up helpers and latency statistics.

All instants are ``time.perf_counter_ns()`` (CLOCK_MONOTONIC on Linux), so they compare
across the HIL processes of one machine. Kernel receive timestamps of python-can messages
are CLOCK_REALTIME seconds; `ClockMap` converts them to the monotonic scale. Standard
library only (as the whole runtime layer).

The schedule is absolute: tick k is due at ``t0 + k * period`` whatever happened before,
so a late cycle never shifts the later ones (no drift). A waiting loop sleeps in the
caller's receive call until ``spin`` before the deadline, then polls until it passes
(`wait_until`); wake-up lateness (actual wake minus deadline) and compute time (work
after the wake) are recorded separately.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

now_ns = time.perf_counter_ns

#: Lockstep has no deadlines: a node waits for its peer however slow the machine is. Every
#: wall-clock supervision window (stale feedback, heartbeats, set-up steps, the wait for a
#: command or a SYNC, idle exits) is at least this long in lockstep, so only a peer that
#: is gone trips it, never a slow one. 60 s: inside CiA 301's 16-bit heartbeat consumer
#: time (65.535 s); a harness that knows its machine may pass a longer or shorter one.
LOCKSTEP_WINDOW_S = 60.0

#: How a HIL run is paced: real time (each node on its own clock, a deadline every
#: period) or lockstep (each node waits for its peer's frame, however slow the machine).
RunMode = Literal["realtime", "lockstep"]

@dataclass(frozen=True)
class Schedule:
    """Absolute tick schedule: tick k is due at ``t0_ns + k * period_ns``."""

    t0_ns: int
    period_ns: int

    @classmethod
    def starting_now(cls, rate_hz: float, lead_ns: int = 0) -> Schedule:
        """Tick 0 due `lead_ns` from now."""
        return cls(now_ns() + lead_ns, round(1e9 / rate_hz))

    def due(self, k: int) -> int:
        return self.t0_ns + k * self.period_ns


def wait_until(deadline_ns: int, spin_ns: int, poll: Callable[[float], object]) -> int:
    """Block in ``poll(timeout_s)`` until `spin_ns` before the deadline, then call
    ``poll(0.0)`` until it has passed; returns the wake-up instant (>= deadline).

    `poll` is the caller's receive-and-handle step: frames that arrive while waiting are
    processed at once, so the wait doubles as the receive loop.
    """
    while True:
        t = now_ns()
        left = deadline_ns - t
        if left <= 0:
            return t
        poll((left - spin_ns) / 1e9 if left > spin_ns else 0.0)


class ClockMap:
    """Maps CLOCK_REALTIME seconds (kernel rx timestamps) to perf_counter_ns."""

    def __init__(self, samples: int = 20) -> None:
        best = None
        for _ in range(samples):
            a = now_ns()
            wall = time.time_ns()
            b = now_ns()
            if best is None or b - a < best[0]:
                best = (b - a, wall - (a + b) // 2)
        assert best is not None
        self.offset_ns = best[1]

    def to_mono_ns(self, wall_s: float) -> int:
        return round(wall_s * 1e9) - self.offset_ns


@dataclass(frozen=True)
class LatencyStats:
    """Percentiles of a latency sample, in microseconds (NaN for an empty sample)."""

    n: int
    p50: float
    p99: float
    p99_9: float
    max: float
    mean: float


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) of sorted values, linearly interpolated between the
    closest ranks (numpy's default 'linear' method)."""
    n = len(sorted_values)
    h = (n - 1) * q / 100.0
    lo = math.floor(h)
    hi = min(lo + 1, n - 1)
    a, b = sorted_values[lo], sorted_values[hi]
    return a + (h - lo) * (b - a)


def latency_stats(values_ns: Iterable[float]) -> LatencyStats:
    """p50 / p99 / p99.9 / max / mean of nanosecond values (NaN ignored), in us."""
    a = sorted(float(v) for v in values_ns if math.isfinite(v))
    if not a:
        nan = math.nan
        return LatencyStats(0, nan, nan, nan, nan, nan)
    p50, p99, p999 = (percentile(a, q) for q in (50.0, 99.0, 99.9))
    return LatencyStats(len(a), p50 / 1e3, p99 / 1e3, p999 / 1e3, a[-1] / 1e3,
                        math.fsum(a) / len(a) / 1e3)


class LatencyAccumulator:
    """`latency_stats` of a stream in bounded memory, for runs of any length: n, max and
    mean exact; the percentiles from a histogram of logarithmic bins (8 significant bits:
    a bin's midpoint is within 0.4 % of every value in it), interpolated between ranks as
    `percentile` does. Memory: at most a few thousand bins, whatever the run's length."""

    __slots__ = ("_bins", "_max", "_sum", "n")

    def __init__(self) -> None:
        self._bins: dict[int, int] = {}
        self.n = 0
        self._sum = 0.0
        self._max = -math.inf

    def add(self, value_ns: float) -> None:
        if not math.isfinite(value_ns):
            return
        self.n += 1
        self._sum += value_ns
        if value_ns > self._max:
            self._max = value_ns
        key = _bin_of(value_ns)
        self._bins[key] = self._bins.get(key, 0) + 1

    def stats(self) -> LatencyStats:
        if not self.n:
            nan = math.nan
            return LatencyStats(0, nan, nan, nan, nan, nan)
        ordered = sorted((_bin_value(k), c) for k, c in self._bins.items())

        def at(rank: int) -> float:
            seen = 0
            for value, count in ordered:
                seen += count
                if rank < seen:
                    return value
            return ordered[-1][0]

        def pct(q: float) -> float:
            h = (self.n - 1) * q / 100.0
            lo = math.floor(h)
            a, b = at(lo), at(min(lo + 1, self.n - 1))
            return min(a + (h - lo) * (b - a), self._max)

        return LatencyStats(self.n, pct(50.0) / 1e3, pct(99.0) / 1e3, pct(99.9) / 1e3,
                            self._max / 1e3, self._sum / self.n / 1e3)


def _bin_of(value: float) -> int:
    """Signed bin: 0 for 0, else +-(exponent * 256 + the top 8 bits of the mantissa)."""
    if value == 0:
        return 0
    m, e = math.frexp(abs(value))
    key = (e + 1100) * 256 + int(m * 256)  # e >= -1074: the key stays positive
    return key if value > 0 else -key


def _bin_value(key: int) -> float:
    """The midpoint of a bin (exact for 0)."""
    if key == 0:
        return 0.0
    e, q = divmod(abs(key), 256)
    value = math.ldexp((q + 0.5) / 256, e - 1100)
    return value if key > 0 else -value


@contextmanager
def gc_paused() -> Iterator[None]:
    """No cyclic garbage collection inside (its pauses cost milliseconds); the objects
    alive at entry are frozen out of later collections. Collected again at exit."""
    gc.collect()
    gc.freeze()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.unfreeze()

