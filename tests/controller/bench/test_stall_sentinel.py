"""The platform-stall sentinel: gap detection on a real process, and the attribution of
late ticks (controller/stall_sentinel.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.bench.stall_sentinel import (
    MIN_OVERLAP,
    SentinelConfig,
    attribute_misses,
    disturbed_ticks,
    loop_budget,
    percentiles_us,
    read_gaps,
    stalled_intervals,
    stalled_ns,
    write_gaps,
)

MS = 1_000_000


def test_config_follows_the_loop_period() -> None:
    assert SentinelConfig.for_rate(25.0) == SentinelConfig(5 * MS, 5 * MS // 2)  # P/8
    assert SentinelConfig.for_rate(1000.0).period_ns == 2 * MS  # clamped: its wakes cost
    assert SentinelConfig.for_rate(1.0).period_ns == 5 * MS
    with pytest.raises(ValueError, match="> 0"):
        SentinelConfig(0, 1)


def test_stalls_count_only_when_every_cpu_was_in_a_gap() -> None:
    cpu0 = [(10, 50), (100, 120), (200, 210)]
    cpu1 = [(30, 110), (205, 300)]
    assert stalled_intervals([cpu0, cpu1]) == [(30, 50), (100, 110), (205, 210)]
    assert stalled_intervals([cpu0]) == sorted(cpu0)
    assert stalled_intervals([cpu0, []]) == []
    assert stalled_intervals([]) == []
    assert stalled_ns([(30, 50), (100, 110)], 40, 105) == 10 + 5


def test_a_miss_is_the_platforms_only_if_half_its_window_was_stalled() -> None:
    period = 40 * MS
    due = [k * period for k in range(10)]
    whole = [(3 * period - MS, 4 * period + MS)]  # covers tick 3's window
    half = [(5 * period, 5 * period + round(MIN_OVERLAP * period))]
    short = [(7 * period + MS, 7 * period + 19 * MS)]  # 18 ms of 40
    before = [(9 * period - 30 * MS, 9 * period)]  # ends as tick 9's window begins
    stalls = whole + half + short + before
    platform, loop = attribute_misses([3, 5, 7, 8, 9, 2], due, period, stalls)
    assert platform == (3, 5, 8)
    assert loop == (7, 9, 2)
    assert attribute_misses([3], due, period, []) == ((), (3,))


def test_a_cycle_is_disturbed_by_a_gap_of_any_cpu_within_its_window() -> None:
    period = 4 * MS
    due = [1000 + k * period for k in range(12)]
    cpu0 = [(due[2] + MS, due[2] + 2 * MS),  # inside tick 2's window
            (due[5] - MS, due[5]),  # ends as tick 5's window begins: tick 4's only
            (due[7] + 3 * MS, due[9] + MS)]  # spans ticks 7, 8, 9
    cpu1 = [(due[3] + 3 * MS, due[4] + 1),  # ticks 3 and 4 (one ns into 4)
            (due[0] - 10 * MS, due[0] - MS)]  # before the run
    got = disturbed_ticks(due, period, [cpu0, cpu1])
    brute = tuple(k for k, t in enumerate(due) if any(
        a < t + period and b > t for g in (cpu0, cpu1) for a, b in g))
    assert got == brute == (2, 3, 4, 7, 8, 9)
    assert disturbed_ticks(due, period, [[], []]) == ()
    assert disturbed_ticks(due, period, [[(due[6], due[6])]]) == ()  # empty gap


def test_the_loop_budget_grows_by_one_per_disturbed_cycle() -> None:
    assert loop_budget(0.001, 1000, 0) == 1
    assert loop_budget(0.001, 999, 0) == 0
    assert loop_budget(0.001, 1000, 7) == 8


def test_gap_record_round_trips_and_rejects_other_files(tmp_path: Path) -> None:
    gaps = [(1, 2), (10**18, 10**18 + 5)]
    write_gaps(tmp_path / "g.csv", gaps)
    assert read_gaps(tmp_path / "g.csv") == gaps
    (tmp_path / "bad.csv").write_text("tick,late\n1,0\n")
    with pytest.raises(ValueError, match="not a sentinel gap record"):
        read_gaps(tmp_path / "bad.csv")


def test_percentiles_are_nearest_rank() -> None:
    v = list(range(1000, 1001 * 1000, 1000))[::-1]  # 1..1000 us, unsorted
    p = percentiles_us(v)  # rank ceil(q n): the 500th, 990th, 999th smallest
    assert (p["p50"], p["p99"], p["p99_9"], p["max"]) == (500.0, 990.0, 999.0, 1000.0)
    assert percentiles_us([7000])["p50"] == 7.0
    assert percentiles_us([]) == {"p50": None, "p99": None, "p99_9": None, "max": None}


def test_the_sentinel_process_sees_a_real_stall(tmp_path: Path) -> None:
    """SIGSTOP freezes the sentinel for 120 ms: it must record a gap spanning it."""
    out, summary, ready = tmp_path / "gaps.csv", tmp_path / "s.json", tmp_path / "ready"
    period_us = 1000.0
    proc = subprocess.Popen([sys.executable, "-m", "controller", "sentinel", "--period-us",
                             repr(period_us), "--threshold-us", "500", "--rt-priority", "0",
                             "--out", str(out), "--summary", str(summary), "--ready",
                             str(ready)])
    try:
        end = time.monotonic() + 60
        while not ready.exists():
            assert proc.poll() is None and time.monotonic() < end
            time.sleep(0.01)
        time.sleep(0.2)
        t_stop = time.perf_counter_ns()
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(0.12)
        t_cont = time.perf_counter_ns()
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    gaps = read_gaps(out)
    stall = [(a, b) for a, b in gaps if a <= t_cont and b >= t_cont]
    assert len(stall) == 1, gaps
    a, b = stall[0]
    slack = 2 * round(period_us * 1e3)
    assert t_stop - slack <= a <= t_stop + slack
    assert b - a >= t_cont - t_stop - slack
    s = json.loads(summary.read_text())
    assert s["gaps"] == len(gaps) and s["gap_ms_max"] >= (b - a) / 1e6 - 1e-9
    assert s["wakes"] > 300 and s["rt_priority"] == 0
