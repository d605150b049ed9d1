"""The frame schedule read from the DBC (controller.bus.own.schedule)."""

from __future__ import annotations

from controller.bus.own import schedule
from controller.bus.own.schedule import SCHEDULE, STATUS_PERIOD, TELEMETRY_PERIOD, due


def test_periods_and_phases_come_from_the_dbc_attributes() -> None:
    got = {name: (f.period, f.phase) for name, f in SCHEDULE.items()}
    assert got == {"FEEDBACK": (1, 0), "FORCE_CMD": (1, 0), "DRIVE_STATUS": (10, 0),
                   "CTRL_STATUS": (10, 5), "CTRL_TELEMETRY[B_HAT]": (10, 1),
                   "CTRL_TELEMETRY[ALPHA0_HAT]": (10, 2),
                   "CTRL_TELEMETRY[ALPHA1_HAT]": (10, 3), "CTRL_TELEMETRY[F_HAT]": (10, 4)}
    assert TELEMETRY_PERIOD == STATUS_PERIOD == 10


def test_no_tick_carries_two_of_the_ten_tick_frames() -> None:
    slow = [f for f in schedule.hil_schedule() if f.period > 1]
    for k in range(100):
        assert sum(f.due(k) for f in slow) <= 1
    assert due("CTRL_STATUS", 15) and not due("CTRL_STATUS", 14)
