"""Sequence counters of the CAN matrix: their moduli (from the DBC), per-ID continuity on
the receive side, and the one tick unwrap every node uses.

FEEDBACK's Tick is the drive's tick k modulo 256 (it is that frame's sequence counter);
FORCE_CMD echoes the tick it answers; every other frame carries a 4-bit Alive counter.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from controller.bus.own.dbc import SIGNAL_FORMATS
from controller.bus.own.frames import (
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
    SKIPPED = "skipped"  # previous + 1 + lost: `lost` frames missing, 1 .. modulus/2 - 2
    OLDER = "older"  # behind the newest (delta >= modulus/2): late, reordered or replayed


@dataclass(frozen=True)
class AliveResult:
    status: Continuity
    arbitration_id: int
    counter: int
    previous: int | None
    lost: int  # frames missing before this one (SKIPPED only), in 1 .. modulus/2 - 2

    @property
    def ok(self) -> bool:
        return self.status in (Continuity.FIRST, Continuity.OK)

    @property
    def accepted(self) -> bool:
        """The frame is newer than the previous one of its ID (FIRST, OK or SKIPPED)."""
        return self.status not in (Continuity.REPEATED, Continuity.OLDER)

    @property
    def advance(self) -> int:
        """Counter steps from the previous frame: 1 + lost (0 for FIRST, REPEATED, OLDER)."""
        return 1 + self.lost if self.status in (Continuity.OK, Continuity.SKIPPED) else 0


class AliveChecker:
    """Per-ID counter continuity on the receive side.

    With modulus M and delta = (counter - previous) mod M: 0 is REPEATED, 1 OK, 2 .. M/2 - 1
    SKIPPED (delta - 1 frames lost; the reference moves on), M/2 .. M - 1 OLDER: behind the
    newest frame (late, reordered or replayed), never taken for a skip forward. Neither a
    repeated nor an older counter moves the reference. A gap of n frames is
    indistinguishable from n + k M frames, and M/2 or more lost frames look older: after
    such an outage the receiver rejects until the sender's counter comes round (at most
    M/2 frames) or the checker is reset.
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
                            (Continuity.SKIPPED, delta - 1) if delta < modulus // 2 else
                            (Continuity.OLDER, 0))
        if status not in (Continuity.REPEATED, Continuity.OLDER):
            self._last[arbitration_id] = counter
        return AliveResult(status, arbitration_id, counter, previous, lost)

    def undo(self, result: AliveResult) -> None:
        """Take back a frame `check` accepted (the node found it is not the sender's):
        the reference is the previous counter again."""
        if result.status in (Continuity.REPEATED, Continuity.OLDER):
            return
        if result.previous is None:
            self._last.pop(result.arbitration_id, None)
        else:
            self._last[result.arbitration_id] = result.previous

    def reset(self, arbitration_id: int | None = None) -> None:
        """Forget one ID (or all): its next frame is FIRST."""
        if arbitration_id is None:
            self._last.clear()
        else:
            self._last.pop(arbitration_id, None)
