"""What every node's receive side checks first: a classic CAN data frame with an 11-bit
identifier (this project's frames and CANopen's predefined connection set are nothing
else). `not_classic` names what else a python-can message is; each node decides what that
means to it (rejected, ignored, or passed on to a decoder that names it better)."""

from __future__ import annotations

import enum
from typing import Any


class NotClassic(enum.Enum):
    """Why a frame is not a classic 11-bit data frame, in the order checked."""

    ERROR = "CAN error frame"
    FD = "CAN FD frame"
    EXTENDED = "29-bit identifier"
    REMOTE = "remote frame"


def not_classic(msg: Any) -> NotClassic | None:
    """None for a classic data frame with an 11-bit identifier, else what it is (an error
    frame first, then CAN FD, a 29-bit identifier, a remote frame)."""
    if msg.is_error_frame:
        return NotClassic.ERROR
    if getattr(msg, "is_fd", False):
        return NotClassic.FD
    if msg.is_extended_id:
        return NotClassic.EXTENDED
    if msg.is_remote_frame:
        return NotClassic.REMOTE
    return None
