"""The validating receive side every HIL node shares: decode, check, count, log.

`Receiver.receive` passes each CAN message through `frames.decode_can` (ID, DLC, CRC,
ranges, reserved bits) and the per-ID counter check (`controller.bus.own.counters`), ignores
the node's own IDs, and counts and logs every rejection by reason (`RxStats`), raising
the matching STATUS fault flag (`controller.bus.rejects`). Rejected frames are never
handed to the node.
"""

from __future__ import annotations

import logging
from typing import Any

import can

from controller.bus.own import counters, frames
from controller.bus.own.dbc import frame_name
from controller.bus.rejects import LOG_LIMIT, RejectLog

_FLAG_OF = {"BadCrc": "CRC_ERROR", "WrongDlc": "DLC_ERROR", "NotClassicCan": "DLC_ERROR",
            "OutOfRange": "RANGE_ERROR",
            "ReservedBits": "RANGE_ERROR", "Repeated": "COUNTER_ERROR",
            "Older": "COUNTER_ERROR", "Ahead": "COUNTER_ERROR"}


class Receiver:
    """The validating receive side every node shares.

    Each frame goes through `frames.decode_can` (ID, DLC, CRC, ranges, reserved bits),
    then the per-ID counter check (`counters.AliveChecker`). Frames with an ID this node
    transmits are ignored (the udp transport echoes them; on a real bus they would be a
    second sender). Rejections are counted by reason, logged (the first `log_limit` of
    each reason, then suppressed and counted) and raise the matching STATUS fault flag
    until `take_flags`. A repeated counter is rejected (stale or stuck sender), so is one
    behind the newest (late, reordered or replayed); a skipped one is accepted and its
    missing frames are counted as lost.
    """

    def __init__(self, node: str, own_ids: set[int], log: logging.Logger,
                 log_limit: int = LOG_LIMIT) -> None:
        self._frames = frames
        self.node, self.own_ids, self.log, self.log_limit = node, own_ids, log, log_limit
        self.alive = counters.AliveChecker()
        self.rejects = RejectLog(log, node, limit=log_limit)
        self.stats = self.rejects.stats
        self._flags = frames.Fault(0)
        self.last_reject: str | None = None  # reason of the newest rejection

    def receive(self, msg: can.Message) -> tuple[Any, Any] | None:
        """(decoded frame, AliveResult) of a valid frame, None if rejected or ignored."""
        f = self._frames
        self.stats.received += 1
        if msg.arbitration_id in self.own_ids and not msg.is_extended_id:
            self.stats.ignored_own += 1
            return None
        try:
            frame = f.decode_can(msg)
        except f.FrameError as exc:
            self.reject(type(exc).__name__, str(exc))
            return None
        result = self.alive.check(frame)
        if result.status is counters.Continuity.REPEATED:
            self.reject("Repeated", f"{frame_name(result.arbitration_id)}: counter "
                        f"{result.counter} repeated")
            return None
        if result.status is counters.Continuity.OLDER:
            self.reject("Older", f"{frame_name(result.arbitration_id)}: counter "
                        f"{result.counter} is behind the newest {result.previous} (late, "
                        "reordered or replayed)")
            return None
        if result.status is counters.Continuity.SKIPPED:
            self.stats.lost += result.lost
            self.stats.skips += 1
            self._flags |= f.Fault.COUNTER_ERROR
            self._log("Skipped", f"{frame_name(result.arbitration_id)}: counter "
                      f"{result.previous} -> {result.counter}, {result.lost} frame(s) lost")
        self.stats.accepted += 1
        return frame, result

    def reject(self, reason: str, detail: str, flag: Any = None) -> None:
        """Count and log one rejected frame (also for node-level checks, e.g. stale)."""
        self.last_reject = reason
        name = _FLAG_OF.get(reason)
        if flag is not None:
            self._flags |= flag
        elif name is not None:
            self._flags |= self._frames.Fault[name]
        self.rejects.reject(reason, detail)

    def _log(self, reason: str, text: str) -> None:
        seen = self.stats.rejected.get(reason, 0) if reason != "Skipped" else self.stats.skips
        self.rejects.note(reason, text, seen)

    def take_flags(self) -> Any:
        """Fault flags raised since the last call (for the next STATUS frame)."""
        flags, self._flags = self._flags, self._frames.Fault(0)
        return flags

    def summary_lines(self) -> list[str]:
        s = self.stats
        lines = [f"{self.node}: received {s.received}, accepted {s.accepted}, "
                 f"rejected {s.rejected_total} {dict(s.rejected)}, lost {s.lost}"]
        if self.rejects.suppressed:
            lines.append(f"{self.node}: suppressed log lines {self.rejects.suppressed}")
        return lines
