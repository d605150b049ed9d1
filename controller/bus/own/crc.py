"""CRC-8 SAE J1850 and the end-to-end frame CRC of the friction-hil CAN matrix."""

from __future__ import annotations

POLY = 0x1D
INIT = 0xFF
XOROUT = 0xFF
CHECK = 0x4B  # crc8_j1850(b"123456789")


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _table()


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, no reflection (check 0x4B)."""
    crc = INIT
    for byte in data:
        crc = _TABLE[crc ^ byte]
    return crc ^ XOROUT


def frame_crc(arbitration_id: int, data: bytes) -> int:
    """E2E CRC of a frame: crc8_j1850 over [arbitration_id & 0xFF] + data[0:7].

    The frame ID's low byte is the data ID (AUTOSAR E2E profile 1 style, prepended);
    byte 7 (the CRC itself) is excluded, every other byte incl. reserved bits is covered.
    """
    if len(data) < 7:
        raise ValueError(f"frame_crc needs at least 7 data bytes, got {len(data)}")
    return crc8_j1850(bytes((arbitration_id & 0xFF,)) + bytes(data[:7]))
