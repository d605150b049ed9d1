"""Cycle timing (controller.runtime.timing): absolute schedule, waiting, clock mapping,
latency statistics (the numpy-free percentiles equal numpy's)."""

from __future__ import annotations

import gc
import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.runtime import timing
from controller.runtime.timing import (
    ClockMap,
    Schedule,
    gc_paused,
    latency_stats,
    now_ns,
    percentile,
    wait_until,
)


def test_schedule_is_absolute() -> None:
    s = Schedule(1_000, 4_000_000)
    assert [s.due(k) for k in range(3)] == [1_000, 4_001_000, 8_001_000]
    assert Schedule.starting_now(250.0).period_ns == 4_000_000


def test_wait_until_polls_until_the_deadline_and_never_returns_early(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """On a clock that only `poll` advances (a sleep of exactly its timeout, a spin of
    1 us), so the outcome does not depend on how busy the machine is."""
    clock = [1_000_000_000]
    timeouts: list[float] = []

    def poll(timeout: float) -> None:
        timeouts.append(timeout)
        clock[0] += round(timeout * 1e9) if timeout else 1_000

    monkeypatch.setattr(timing, "now_ns", lambda: clock[0])
    deadline = clock[0] + 20_000_000
    woke = wait_until(deadline, 2_000_000, poll)
    assert woke >= deadline
    assert timeouts[0] == pytest.approx(0.018)  # slept until the spin window,
    assert timeouts[1:] and set(timeouts[1:]) == {0.0}  # then spun (poll(0)) to it


def test_clock_map_maps_wall_time_to_the_monotonic_scale() -> None:
    cm = ClockMap()
    mono = cm.to_mono_ns(time.time())
    assert abs(mono - now_ns()) < 5_000_000


@given(st.lists(st.floats(0, 1e9, allow_nan=False), min_size=1, max_size=200),
       st.sampled_from([0.0, 50.0, 99.0, 99.9, 100.0]))
def test_percentile_equals_numpy_linear(values: list[float], q: float) -> None:
    got = percentile(sorted(values), q)
    want = float(np.percentile(values, q))
    assert math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-9)


def test_latency_stats_in_us_ignoring_nan_and_empty() -> None:
    st_ = latency_stats([1000.0, 2000.0, math.nan, 3000.0])
    assert (st_.n, st_.p50, st_.max, st_.mean) == (3, 2.0, 3.0, 2.0)
    empty = latency_stats([])
    assert empty.n == 0 and math.isnan(empty.p99)


def test_gc_paused_disables_and_restores_collection() -> None:
    assert gc.isenabled()
    with gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()


def test_the_streamed_statistics_match_latency_stats_within_their_bins() -> None:
    """LatencyAccumulator (bounded memory) against latency_stats (every value kept) on a
    heavy-tailed sample with negatives and zeros: n, max, mean exact, percentiles within
    the bins' 0.4 %."""
    import random

    from controller.runtime.timing import LatencyAccumulator

    rng = random.Random(1)
    values = [round(rng.lognormvariate(11, 1.2)) for _ in range(20000)]
    values += [0, 0, -5000, -120, math.nan]
    acc = LatencyAccumulator()
    for v in values:
        acc.add(v)
    got, want = acc.stats(), latency_stats(values)
    assert got.n == want.n and got.max == want.max
    assert math.isclose(got.mean, want.mean, rel_tol=1e-12)
    for q in ("p50", "p99", "p99_9"):
        assert math.isclose(getattr(got, q), getattr(want, q), rel_tol=0.004), q
    assert len(acc._bins) < 3000
