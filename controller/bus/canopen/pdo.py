"""Mapped PDOs as precompiled codecs: a mapping (CiA 301 entries index << 16 | sub << 8 |
bits) becomes one `struct.Struct`, so encoding or decoding a PDO is one call (about 1 us)
instead of the canopen library's per-variable path.

Only byte-aligned entries of whole data types are supported (8, 16, 32 bits of the
object's own type, as every CiA 402 drive maps its process data); anything else is
refused when the codec is built, not on the wire.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

#: CiA 301 data types (DataType of an EDS entry) -> struct code, bits.
DATA_TYPES: dict[int, tuple[str, int]] = {
    0x0001: ("?", 8),   # BOOLEAN (mapped as a byte)
    0x0002: ("b", 8),   # INTEGER8
    0x0003: ("h", 16),  # INTEGER16
    0x0004: ("i", 32),  # INTEGER32
    0x0005: ("B", 8),   # UNSIGNED8
    0x0006: ("H", 16),  # UNSIGNED16
    0x0007: ("I", 32),  # UNSIGNED32
    0x0008: ("f", 32),  # REAL32
}
MAX_PDO_BITS = 64


class PdoError(ValueError):
    """A PDO frame that does not fit its mapping (length)."""


@dataclass(frozen=True, order=True)
class MappingEntry:
    """One mapped object: index, sub-index, length in bits."""

    index: int
    sub: int
    bits: int

    @property
    def raw(self) -> int:
        """The 32-bit value of the mapping parameter entry (0x16xx / 0x1Axx sub 1..8)."""
        return self.index << 16 | self.sub << 8 | self.bits

    @classmethod
    def from_raw(cls, raw: int) -> MappingEntry:
        return cls(raw >> 16 & 0xFFFF, raw >> 8 & 0xFF, raw & 0xFF)

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X}/{self.bits}"


class PdoCodec:
    """The codec of one mapped PDO: `encode(*values)` -> bytes, `decode(data)` -> tuple,
    values in mapping order as raw integers (or floats for REAL32)."""

    def __init__(self, name: str, entries: Sequence[MappingEntry],
                 data_types: Sequence[int]) -> None:
        if len(entries) != len(data_types):
            raise ValueError(f"{name}: {len(entries)} entries but {len(data_types)} types")
        if not 1 <= len(entries) <= 8:
            raise ValueError(f"{name}: a PDO maps 1..8 objects, got {len(entries)}")
        codes = []
        for entry, dtype in zip(entries, data_types, strict=True):
            if dtype not in DATA_TYPES:
                raise ValueError(f"{name}: {entry} has data type 0x{dtype:04X}, which cannot "
                                 "be mapped here (numbers of 8, 16 or 32 bits only)")
            code, bits = DATA_TYPES[dtype]
            if entry.bits != bits:
                raise ValueError(f"{name}: {entry} maps {entry.bits} bits of a {bits}-bit "
                                 "object; only whole objects are supported")
            codes.append(code)
        self.name = name
        self.entries = tuple(entries)
        self.struct = struct.Struct("<" + "".join(codes))
        if 8 * self.struct.size > MAX_PDO_BITS:
            raise ValueError(f"{name}: {8 * self.struct.size} bits exceed a PDO's 64")
        self.length = self.struct.size
        self.encode = self.struct.pack  # bound once: the cyclic path's single call

    def decode(self, data: bytes | bytearray) -> tuple[int | float, ...]:
        if len(data) != self.length:
            raise PdoError(f"{self.name}: {len(data)} bytes, the mapping has {self.length}")
        return self.struct.unpack(data)

    def indices(self) -> tuple[int, ...]:
        return tuple(e.index for e in self.entries)

    def __repr__(self) -> str:
        return f"PdoCodec({self.name}: {', '.join(map(str, self.entries))})"
