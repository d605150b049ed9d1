"""Bus load of the HIL frame schedule (controller.bus.busload) with worst-case stuffing."""

from __future__ import annotations

import pytest

from controller.bus import busload
from controller.bus.own.schedule import hil_schedule


def test_frame_bits_worst_case_stuffing() -> None:
    assert busload.frame_bits(8) == 135
    assert busload.frame_bits(0) == 55
    assert busload.frame_bits(8, stuffing=False) == 111
    assert busload.frame_bits(8, extended=True) == 160
    with pytest.raises(ValueError):
        busload.frame_bits(9)


def test_hil_schedule_bus_load() -> None:
    sched = hil_schedule()
    assert len(sched) == 8  # 2 per-tick frames, 2 status, 4 telemetry pages
    mean = busload.mean_bits_per_cycle(sched)
    assert mean == pytest.approx(2 * 135 + 6 * 135 / 10)
    assert busload.peak_bits_per_cycle(sched) == 3 * 135
    assert busload.bus_load(mean, 500e3) == pytest.approx(0.702)
    assert busload.bus_load(mean, 1e6) == pytest.approx(0.351)
    assert busload.bus_load(busload.peak_bits_per_cycle(sched), 1e6) < 0.5
