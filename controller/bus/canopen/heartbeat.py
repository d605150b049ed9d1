"""The heartbeat consumer entry (CiA 301 object 0x1016, sub 1..n, UNSIGNED32): bits 31-24
reserved (0), bits 23-16 the node-ID watched (UNSIGNED8), bits 15-0 the consumer time in
ms (UNSIGNED16). An entry with time 0, or node-ID 0 or above 127, is not used (CiA 301
7.5.2.33). The master writes it (`encode`), the drive reads it (`parse`)."""

from __future__ import annotations

from dataclasses import dataclass

MAX_TIME_MS = 0xFFFF  # 16-bit milliseconds
MAX_NODE_ID = 127


@dataclass(frozen=True, slots=True)
class ConsumerEntry:
    """One 0x1016 entry: the node watched and its consumer time [ms]."""

    node_id: int
    time_ms: int

    @property
    def used(self) -> bool:
        """Whether the entry watches anything (time > 0, node-ID 1..127)."""
        return bool(self.time_ms) and 1 <= self.node_id <= MAX_NODE_ID

    def encode(self) -> int:
        """The UNSIGNED32 value; ValueError outside the fields' ranges."""
        if not (0 <= self.node_id <= 0xFF and 0 <= self.time_ms <= MAX_TIME_MS):
            raise ValueError(f"heartbeat consumer entry: node-ID {self.node_id!r} must be "
                             f"0..255 and the time {self.time_ms!r} ms 0..{MAX_TIME_MS}")
        return self.node_id << 16 | self.time_ms

    @classmethod
    def parse(cls, value: int) -> ConsumerEntry:
        """The entry of an UNSIGNED32 value; ValueError if the reserved bits 31-24 are
        set."""
        if value < 0 or value >> 24:
            raise ValueError(f"heartbeat consumer entry 0x{value:08X}: bits 31-24 are "
                             "reserved (0)")
        return cls(value >> 16 & 0xFF, value & 0xFFFF)
