"""The validating receive side (controller/receiver.py): what it accepts, rejects, counts
and logs. On the bus it is exercised by tests/hil/test_hil_faults.py."""

from __future__ import annotations

import logging

import can
import pytest

from controller.bus.own import counters, dbc, frames
from controller.bus.own.receiver import Receiver


def _msg(frame: frames.Frame, data: bytes | None = None) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=data or frame.data,
                       is_extended_id=False)


def _fb(tick: int) -> frames.Frame:
    return frames.encode_feedback(frames.Feedback(0.25, -0.01, tick))


@pytest.fixture
def rx(caplog: pytest.LogCaptureFixture) -> Receiver:
    caplog.set_level(logging.WARNING)
    return Receiver("controller", {frames.FORCE_CMD_ID}, logging.getLogger("test.rx"),
                    log_limit=3)


def test_valid_frames_pass_with_their_decoded_values(rx: Receiver) -> None:
    got = rx.receive(_msg(_fb(7)))
    assert got is not None
    frame, result = got
    lsb = dbc.signal_format("FEEDBACK", "Velocity").scale
    assert frame == frames.Feedback(0.25, round(-0.01 / lsb) * lsb, 7)  # the wire's Q.21
    assert result.status is counters.Continuity.FIRST
    assert rx.receive(_msg(_fb(8)))[1].status is counters.Continuity.OK  # type: ignore[index]
    assert (rx.stats.received, rx.stats.accepted, rx.stats.rejected_total) == (2, 2, 0)
    assert rx.take_flags() == frames.Fault(0)


def test_bad_crc_and_wrong_dlc_are_rejected_named_and_flagged(
        rx: Receiver, caplog: pytest.LogCaptureFixture) -> None:
    good = _fb(1)
    corrupt = bytes([*good.data[:7], good.data[7] ^ 0x5A])
    assert rx.receive(_msg(good, corrupt)) is None
    assert rx.last_reject == "BadCrc"
    assert rx.receive(_msg(good, good.data[:6])) is None
    assert rx.last_reject == "WrongDlc"
    assert rx.stats.rejected == {"BadCrc": 1, "WrongDlc": 1}
    assert rx.stats.accepted == 0
    flags = rx.take_flags()
    assert frames.Fault.CRC_ERROR in flags and frames.Fault.DLC_ERROR in flags
    assert rx.take_flags() == frames.Fault(0)  # cleared once taken
    text = caplog.text
    assert "controller: rejected" in text and "[BadCrc]" in text and "[WrongDlc]" in text


def test_repeated_counters_are_rejected_and_skips_count_lost_frames(rx: Receiver) -> None:
    assert rx.receive(_msg(_fb(10))) is not None
    assert rx.receive(_msg(_fb(10))) is None  # stuck or stale sender
    assert rx.last_reject == "Repeated"
    got = rx.receive(_msg(_fb(14)))  # 11, 12, 13 missing: accepted, counted lost
    assert got is not None and got[1].status is counters.Continuity.SKIPPED
    assert (rx.stats.lost, rx.stats.skips) == (3, 1)
    assert frames.Fault.COUNTER_ERROR in rx.take_flags()


def test_own_ids_are_ignored_not_rejected(rx: Receiver) -> None:
    cmd = frames.encode_force_command(frames.ForceCommand(1.5, 3, 0))
    assert rx.receive(_msg(cmd)) is None
    assert rx.stats.ignored_own == 1 and rx.stats.rejected_total == 0
    assert rx.last_reject is None


def test_log_lines_stop_at_the_limit_but_every_rejection_is_counted(
        rx: Receiver, caplog: pytest.LogCaptureFixture) -> None:
    unknown = can.Message(arbitration_id=0x7E5, data=bytes(8), is_extended_id=False)
    for _ in range(10):
        assert rx.receive(unknown) is None
    reason = rx.last_reject
    assert reason is not None and rx.stats.rejected == {reason: 10}
    lines = [r for r in caplog.records if f"[{reason}]" in r.getMessage()]
    assert len(lines) == 3
    assert any("further" in r.getMessage() and "suppressed" in r.getMessage()
               for r in caplog.records)
    assert any("suppressed log lines" in line and "7" in line for line in rx.summary_lines())
