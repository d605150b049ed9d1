"""The SYNC counter both nodes share (`controller.bus.canopen.sync`)."""

from __future__ import annotations

from controller.bus.canopen.sync import SyncCounter


def test_a_producer_counts_1_to_the_overflow_value_then_wraps_to_1() -> None:
    c = SyncCounter(3)
    assert [c.next() for _ in range(7)] == [1, 2, 3, 1, 2, 3, 1]
    assert SyncCounter(0).next() is None  # 0x1019 = 0: SYNC without a counter


def test_a_consumer_expects_1_first_then_the_next_and_counts_the_gap() -> None:
    c = SyncCounter(240)
    assert c.expected() == 1 and c.gap(17) == 0  # nothing taken yet: no gap to count
    c.take(239)
    assert c.expected() == 240 and c.gap(240) == 0
    assert c.gap(2) == 2  # 240 and 1 missing across the wrap
    c.take(240)
    assert c.expected() == 1 and c.gap(1) == 0
    c.overflow = 0  # 0x1019 written to 0 between SYNCs
    assert c.expected() is None and c.gap(5) == 0
