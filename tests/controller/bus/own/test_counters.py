"""Sequence counters (controller.bus.own.counters): continuity per ID, moduli from the DBC,
the tick unwrap."""

from __future__ import annotations

import pytest

from controller.bus.own import frames
from controller.bus.own.counters import (
    TICK_MODULUS,
    AliveChecker,
    Continuity,
    counter_modulus,
    unwrap_tick,
)
from controller.bus.own.frames import (
    Fault,
    Feedback,
    ForceCommand,
    Mode,
    OutOfRange,
    Status,
    decode,
    encode_force_command,
)


def test_moduli_come_from_the_counter_signal_widths() -> None:
    assert TICK_MODULUS == counter_modulus(frames.FEEDBACK_ID) == 256
    assert counter_modulus(frames.FORCE_CMD_ID) == 16  # Alive, 4 bits
    assert counter_modulus(frames.TELEMETRY_ID) == 16


def test_unwrap_tick_is_the_latest_full_tick_with_that_residue() -> None:
    assert unwrap_tick(1000, 1000 % 256) == 1000
    assert unwrap_tick(1000, (1000 - 3) % 256) == 997
    assert unwrap_tick(1000, (1000 + 1) % 256) == 1000 + 1 - 256
    assert unwrap_tick(255 + 255, 0) == 256  # forward window of 255 from tick 255


def test_alive_checker_classifies_ok_repeated_skipped() -> None:
    checker = AliveChecker()
    seq = [ForceCommand(0.0, 0, a) for a in (14, 15, 0, 0, 1, 4)]
    results = [checker.check(c) for c in seq]
    assert [r.status for r in results] == [Continuity.FIRST, Continuity.OK, Continuity.OK,
                                           Continuity.REPEATED, Continuity.OK,
                                           Continuity.SKIPPED]
    assert results[-1].lost == 2 and results[-1].previous == 1
    assert [r.ok for r in results] == [True, True, True, False, True, False]


def test_alive_checker_uses_the_tick_for_feedback_and_is_per_id() -> None:
    checker = AliveChecker()
    assert checker.check(Feedback(0.0, 0.0, 255)).status is Continuity.FIRST
    assert checker.check(Feedback(0.0, 0.0, 0)).status is Continuity.OK  # mod 256
    assert checker.check(ForceCommand(0.0, 0, 9)).status is Continuity.FIRST
    skipped = checker.check(Feedback(0.0, 0.0, 17))
    assert skipped.status is Continuity.SKIPPED and skipped.lost == 16
    drive = Status("DRIVE", Mode.RUN, Fault(0), 0, 3)
    ctrl = Status("CONTROLLER", Mode.RUN, Fault(0), 0, 3)
    assert checker.check(drive).status is Continuity.FIRST
    assert checker.check(ctrl).status is Continuity.FIRST
    assert checker.check(drive).status is Continuity.REPEATED
    checker.reset(frames.DRIVE_STATUS_ID)
    assert checker.check(drive).status is Continuity.FIRST
    with pytest.raises(OutOfRange):
        checker.check_counter(frames.FORCE_CMD_ID, 16)


def test_alive_checker_on_decoded_stream_with_a_lost_frame() -> None:
    checker = AliveChecker()
    sent = [encode_force_command(ForceCommand(1.0, k, k)) for k in range(20)]
    received = [decode(*f) for i, f in enumerate(sent) if i != 7]
    statuses = [checker.check(f).status for f in received]
    assert statuses.count(Continuity.SKIPPED) == 1 and statuses[7] is Continuity.SKIPPED
