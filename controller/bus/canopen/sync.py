"""The SYNC counter of CiA 301 (object 0x1019, "synchronous counter overflow value"):
with an overflow value n (2..240) each SYNC carries a counter that runs 1, 2, .., n, then
1 again; with 0 the SYNC has no counter. One `SyncCounter` serves a producer (`next`, the
master's SYNC) and a consumer (`expected`, `gap`, `take`: the master checking that the
SYNC it sees is its own, the drive counting the SYNCs lost)."""

from __future__ import annotations


class SyncCounter:
    """The counter of the last SYNC sent or taken (None: none yet) and its overflow value
    (0: SYNC without a counter). `overflow` may change between SYNCs (0x1019 by SDO)."""

    __slots__ = ("last", "overflow")

    def __init__(self, overflow: int = 0) -> None:
        self.overflow = overflow
        self.last: int | None = None

    def expected(self) -> int | None:
        """The counter the next SYNC carries: 1 first, then the one after `last` (None:
        no counter)."""
        if not self.overflow:
            return None
        return self.last % self.overflow + 1 if self.last is not None else 1

    def next(self) -> int | None:
        """Produce: the counter of the SYNC about to be sent (it becomes `last`)."""
        counter = self.expected()
        if counter is not None:
            self.last = counter
        return counter

    def gap(self, counter: int) -> int:
        """SYNCs missing before `counter` (0: it is the expected one, or the first)."""
        expected = self.expected()
        if expected is None or self.last is None:
            return 0
        return (counter - expected) % self.overflow

    def take(self, counter: int | None) -> None:
        """Consume: the SYNC with `counter` was accepted."""
        self.last = counter
