"""What every node's receive side counts and how it logs what it could not take: the
counts (`RxStats`, in each node's summary), the "first N of each reason, then counted"
log throttle (`RejectLog`) and the one-line text of a failed ``bus.recv``. Shared by this
project's frames (`controller.bus.own.receiver`), the CiA 402 master and the emulated
drive."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

#: Log lines per rejection reason before the rest are only counted.
LOG_LIMIT = 20


def recv_error_text(exc: BaseException) -> str:
    """One line naming an error `bus.recv` raised (a datagram that is no CAN frame, the
    interface gone) and its cause: python-can chains the decoder's exception."""
    cause = exc.__cause__ or exc.__context__
    text = f"{type(exc).__name__}: {exc}"
    return f"{text} ({type(cause).__name__}: {cause})" if cause is not None else text


@dataclass
class RxStats:
    """What a node's receive side saw (JSON-ready via `to_json`)."""

    received: int = 0
    accepted: int = 0
    ignored_own: int = 0
    lost: int = 0  # frames missing according to counter skips
    skips: int = 0  # skip events
    rejected: dict[str, int] = field(default_factory=dict)  # by reason

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def to_json(self) -> dict[str, object]:
        return {"received": self.received, "accepted": self.accepted,
                "ignored_own": self.ignored_own, "lost": self.lost, "skips": self.skips,
                "rejected_total": self.rejected_total, "rejected": dict(self.rejected)}


class RejectLog:
    """A node's rejections: counted by reason in `stats.rejected`, each reason's first
    `limit` logged as ``<node>: rejected <detail> [<reason>]``, the last of them followed
    by ``<node>: further <reason> messages suppressed (counted)``; the lines not logged
    are counted in `suppressed`. `note` throttles any other repeated warning the same
    way."""

    def __init__(self, log: logging.Logger, node: str, stats: RxStats | None = None,
                 limit: int = LOG_LIMIT) -> None:
        self.log, self.node, self.limit = log, node, limit
        self.stats = stats if stats is not None else RxStats()
        self.suppressed: dict[str, int] = {}

    def reject(self, reason: str, detail: str) -> int:
        """Count one rejected frame and log it (throttled); the reason's count so far."""
        n = self.stats.rejected.get(reason, 0) + 1
        self.stats.rejected[reason] = n
        self.note(reason, f"rejected {detail}", n)
        return n

    def note(self, reason: str, text: str, seen: int) -> None:
        """Log ``<node>: <text> [<reason>]`` if this is one of the reason's first
        `limit` (`seen`: its count, this one included), else count it as suppressed."""
        if seen <= self.limit:
            self.log.warning("%s: %s [%s]", self.node, text, reason)
            if seen == self.limit:
                self.log.warning("%s: further %s messages suppressed (counted)", self.node,
                                 reason)
        else:
            self.suppressed[reason] = self.suppressed.get(reason, 0) + 1
