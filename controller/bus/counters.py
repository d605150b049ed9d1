"""Sequence counters of the CAN matrix: their moduli (from the DBC), per-ID continuity on
the receive side, and the one tick unwrap every node uses.

FEEDBACK's Tick is the drive's tick k modulo 256 (it is that frame's sequence counter);
FORCE_CMD echoes the tick it answers; every other frame carries a 4-bit Alive counter.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from controller.bus.dbc import SIGNAL_FORMATS
from controller.bus.frames import (
    CTRL_STATUS_ID,
    DRIVE_STATUS_ID,
    FEEDBACK_ID,
    FORCE_CMD_ID,
    TELEMETRY_ID,
    AnyFrame,
    Feedback,
    ForceCommand,
    OutOfRange,
    Status,
    counter_signal,
    message_of,
)


def counter_modulus(arbitration_id: int) -> int:
    """Modulus of the message's sequence counter (16 for Alive, 256 for Tick)."""
    message = message_of(arbitration_id)
    return 1 << SIGNAL_FORMATS[(message.name, counter_signal(message))].bits


#: Modulus of the tick that FEEDBACK carries and FORCE_CMD echoes (256).
TICK_MODULUS = counter_modulus(FEEDBACK_ID)
if 1 << SIGNAL_FORMATS[("FORCE_CMD", "Tick")].bits != TICK_MODULUS:
    raise ValueError("FORCE_CMD.Tick must be as wide as FEEDBACK.Tick")


def unwrap_tick(reference: int, wrapped: int, modulus: int = TICK_MODULUS) -> int:
    """The full tick nearest at or below `reference` whose residue is `wrapped`:
    ``reference - ((reference - wrapped) % modulus)``."""
    return reference - ((reference - wrapped) % modulus)


def arbitration_id_of(frame: AnyFrame) -> int:
    """The arbitration ID a frame dataclass is sent with."""
    if isinstance(frame, Feedback):
        return FEEDBACK_ID
    if isinstance(frame, ForceCommand):
        return FORCE_CMD_ID
    if isinstance(frame, Status):
        return DRIVE_STATUS_ID if frame.source == "DRIVE" else CTRL_STATUS_ID
    return TELEMETRY_ID


def sequence_counter(frame: AnyFrame) -> int:
    """The frame's sequence counter: the tick for FEEDBACK, the alive counter otherwise."""
    return frame.tick if isinstance(frame, Feedback) else frame.alive


class Continuity(StrEnum):
    FIRST = "first"  # no previous frame of this ID (start, or after reset)
    OK = "ok"  # previous + 1
    REPEATED = "repeated"  # same counter again: stale / stuck sender or duplicate
    SKIPPED = "skipped"  # previous + 1 + lost: `lost` frames missing (modulo the counter)


@dataclass(frozen=True)
class AliveResult:
    status: Continuity
    arbitration_id: int
    counter: int
    previous: int | None
    lost: int  # frames missing before this one (SKIPPED only), in 1 .. modulus - 2

    @property
    def ok(self) -> bool:
        return self.status in (Continuity.FIRST, Continuity.OK)


class AliveChecker:
    """Per-ID counter continuity on the receive side.

    A repeated counter does not advance the reference; a skip resynchronises on the new
    counter. A gap of n frames is indistinguishable from n + k * modulus frames.
    """

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def check(self, frame: AnyFrame) -> AliveResult:
        """Classify a decoded frame's sequence counter against the previous one of its ID."""
        return self.check_counter(arbitration_id_of(frame), sequence_counter(frame))

    def check_counter(self, arbitration_id: int, counter: int) -> AliveResult:
        modulus = counter_modulus(arbitration_id)
        if not 0 <= counter < modulus:
            raise OutOfRange(arbitration_id, f"counter {counter} outside [0, {modulus - 1}]")
        previous = self._last.get(arbitration_id)
        if previous is None:
            status, lost = Continuity.FIRST, 0
        else:
            delta = (counter - previous) % modulus
            status, lost = ((Continuity.REPEATED, 0) if delta == 0 else
                            (Continuity.OK, 0) if delta == 1 else
                            (Continuity.SKIPPED, delta - 1))
        if status is not Continuity.REPEATED:
            self._last[arbitration_id] = counter
        return AliveResult(status, arbitration_id, counter, previous, lost)

    def reset(self, arbitration_id: int | None = None) -> None:
        """Forget one ID (or all): its next frame is FIRST."""
        if arbitration_id is None:
            self._last.clear()
        else:
            self._last.pop(arbitration_id, None)
