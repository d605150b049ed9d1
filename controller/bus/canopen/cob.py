"""CANopen communication objects (CiA 301) of the predefined connection set: COB-IDs, NMT,
SYNC, EMCY and heartbeat frames, encoded and checked without the canopen library (the
cyclic path of both nodes; the canopen library does SDO and configuration).

COB-IDs for node n (1..127): NMT 0x000, SYNC 0x080, EMCY 0x080 + n, TPDO1..4 0x180 /
0x280 / 0x380 / 0x480 + n, RPDO1..4 0x200 / 0x300 / 0x400 / 0x500 + n, SDO server to
client 0x580 + n, client to server 0x600 + n, heartbeat 0x700 + n.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
SDO_TX_BASE, SDO_RX_BASE = 0x580, 0x600
HEARTBEAT_BASE = 0x700
#: CiA 301 synchronous counter: 0x1019 "overflow value" 2..240 (0: SYNC has no counter).
SYNC_COUNTER_MAX = 240


class CobError(ValueError):
    """A CANopen frame that does not have its object's form (length, values)."""


def check_node_id(node_id: int) -> int:
    if not (isinstance(node_id, int) and 1 <= node_id <= 127):
        raise ValueError(f"CANopen node id must be an integer in 1..127, got {node_id!r}")
    return node_id


def tpdo_id(n: int, node_id: int) -> int:
    """COB-ID of TPDO n (1..4) of the predefined connection set."""
    return 0x180 + 0x100 * (n - 1) + check_node_id(node_id)


def rpdo_id(n: int, node_id: int) -> int:
    """COB-ID of RPDO n (1..4) of the predefined connection set."""
    return 0x200 + 0x100 * (n - 1) + check_node_id(node_id)


def emcy_id(node_id: int) -> int:
    return EMCY_BASE + check_node_id(node_id)


def heartbeat_id(node_id: int) -> int:
    return HEARTBEAT_BASE + check_node_id(node_id)


class NmtCommand(enum.IntEnum):
    """NMT command specifiers (byte 0 of a frame on 0x000; byte 1 is the node, 0 = all)."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    """NMT states as the heartbeat reports them (0: the boot-up message)."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def nmt_frame(command: NmtCommand, node_id: int) -> bytes:
    """Data of an NMT command to one node (node_id 1..127) or all (0)."""
    if not 0 <= node_id <= 127:
        raise ValueError(f"NMT node id must be 0..127, got {node_id!r}")
    return bytes((int(command), node_id))


def decode_nmt(data: bytes) -> tuple[NmtCommand, int]:
    """(command, node id) of an NMT frame."""
    if len(data) != 2:
        raise CobError(f"NMT frame has {len(data)} bytes, expected 2")
    try:
        return NmtCommand(data[0]), data[1]
    except ValueError:
        raise CobError(f"NMT command specifier 0x{data[0]:02X} is unknown") from None


def sync_data(counter: int | None = None) -> bytes:
    """SYNC data: empty, or the counter 1..240."""
    if counter is None:
        return b""
    if not 1 <= counter <= SYNC_COUNTER_MAX:
        raise ValueError(f"SYNC counter must be in 1..{SYNC_COUNTER_MAX}, got {counter!r}")
    return bytes((counter,))


def decode_sync(data: bytes) -> int | None:
    """The counter of a SYNC frame (None: no counter)."""
    if len(data) == 0:
        return None
    if len(data) == 1 and 1 <= data[0] <= SYNC_COUNTER_MAX:
        return data[0]
    raise CobError(f"SYNC with {len(data)} bytes {bytes(data).hex()}: expected none or a "
                   f"counter 1..{SYNC_COUNTER_MAX}")


def heartbeat_data(state: NmtState, toggle: bool = False) -> bytes:
    return bytes((int(state) | (0x80 if toggle else 0),))


def decode_heartbeat(data: bytes) -> NmtState:
    """The NMT state a heartbeat (or boot-up) frame reports."""
    if len(data) != 1:
        raise CobError(f"heartbeat has {len(data)} bytes, expected 1")
    try:
        return NmtState(data[0] & 0x7F)
    except ValueError:
        raise CobError(f"heartbeat state 0x{data[0] & 0x7F:02X} is unknown") from None


_EMCY = struct.Struct("<HB5s")


@dataclass(frozen=True)
class Emcy:
    """An emergency message: error code (0x603F's value), error register (0x1001) and
    five manufacturer-specific bytes."""

    code: int
    register: int = 0
    data: bytes = b"\0" * 5

    def encode(self) -> bytes:
        return _EMCY.pack(self.code, self.register, self.data.ljust(5, b"\0")[:5])

    @classmethod
    def decode(cls, data: bytes) -> Emcy:
        if len(data) != 8:
            raise CobError(f"EMCY has {len(data)} bytes, expected 8")
        code, register, extra = _EMCY.unpack(bytes(data))
        return cls(code, register, extra)


#: Error register (0x1001) bits set with an EMCY: generic, and communication errors.
ERROR_REGISTER_GENERIC, ERROR_REGISTER_COMMUNICATION = 0x01, 0x10
