"""The emulated CiA 402 drive's object dictionary: values, defaults, what an SDO write may
change (CiA 301 / 402 rules, refused with an SDO abort code), and the PDOs as precompiled
codecs (`controller.bus.canopen.pdo.PdoCodec`) built from the current mapping.

The canopen library's LocalNode keeps the written bytes and answers SDO; this module keeps
the decoded value of every object beside it (`DriveObjects.values`), so the cyclic path
reads plain attributes and never goes through the SDO machinery.

PDO configuration (CiA 301 7.5.2.35-38): a PDO's mapping (0x16xx / 0x1Axx) and its
transmission type change only while its COB-ID has bit 31 (not valid) set; mapping
entries only while sub 0 is 0; writing sub 0 checks that every entry maps an existing,
PDO-mappable object of the PDO's direction (RPDO: writable, TPDO: readable) with its whole
length, at most 64 bits in all; bits 0-10 of a valid COB-ID do not change. Transmission
types: TPDO 1..240 (every n-th SYNC); RPDO 0..240 (synchronous: acts at the next SYNC) and
254 / 255 (acts on reception). Everything else is refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.heartbeat import ConsumerEntry
from controller.bus.canopen.pdo import DATA_TYPES, MAX_PDO_BITS, MappingEntry, PdoCodec

#: SDO abort codes (CiA 301 table 22) the drive answers with.
ABORT_UNSUPPORTED = 0x0601_0000
ABORT_NO_OBJECT = 0x0602_0000
ABORT_CANNOT_MAP = 0x0604_0041
ABORT_PDO_LENGTH = 0x0604_0042
ABORT_INCOMPATIBLE = 0x0604_0043
ABORT_VALUE_RANGE = 0x0609_0030
ABORT_TOO_HIGH = 0x0609_0031
ABORT_TOO_LOW = 0x0609_0032
ABORT_DEVICE_STATE = 0x0800_0022

COB_ID_MASK = 0x7FF
RTR_NOT_ALLOWED, EXTENDED_FRAME = 1 << 30, 1 << 29
#: Transmission types this drive supports (see the module's docstring).
TPDO_TYPES = frozenset(range(1, 241))
RPDO_TYPES = frozenset(range(0, 241)) | {254, 255}
ASYNC_TYPES = frozenset({254, 255})
#: Objects whose change would alter the running loop or what the master configured to
#: supervise it (the torque limit, the master-heartbeat watchdog, the fault reaction, the
#: SYNC counter): refused in OPERATION ENABLED with 0x08000022, as drives that lock their
#: parameters while enabled do, so a third party on the bus cannot lift them mid-run.
FIXED_WHILE_ENABLED = frozenset({eds.CYCLE_PERIOD, eds.INTERPOLATION_PERIOD, eds.SYNC_COB_ID,
                                 eds.INCREMENTS_PER_M, eds.FORCE_PER_TORQUE,
                                 eds.RATED_TORQUE, eds.MAX_TORQUE, eds.HEARTBEAT_CONSUMER,
                                 eds.FAULT_REACTION_OPTION, eds.SYNC_OVERFLOW})
#: Objects that must be >= 1 (counts, scale factors, the deceleration).
POSITIVE = frozenset({eds.INCREMENTS_PER_M, eds.RATED_TORQUE, eds.QUICK_STOP_DECELERATION,
                      eds.RPDO_TIMEOUT_PERIODS, eds.SYNC_LOSS_PERIODS,
                      eds.STANDSTILL_WINDOW})
MIN_CYCLE_US = 100


def abort(code: int) -> SdoAbortedError:
    return SdoAbortedError(code)


@dataclass(frozen=True)
class PdoChannel:
    """One valid PDO as the cyclic path uses it: COB-ID, transmission type, the codec of
    its mapping and the (index, sub) of each mapped object in order."""

    kind: str  # "RPDO" or "TPDO"
    number: int
    cob_id: int
    trans_type: int
    codec: PdoCodec
    objects: tuple[tuple[int, int], ...]

    @property
    def name(self) -> str:
        return f"{self.kind}{self.number}"

    @property
    def synchronous(self) -> bool:
        return self.trans_type not in ASYNC_TYPES


class DriveObjects:
    """Decoded values of every object of an object dictionary, its defaults, the write
    rules, and the PDO channels of the current configuration."""

    def __init__(self, od: Any, node_id: int) -> None:
        self.od, self.node_id = od, node_id
        self.defaults: dict[tuple[int, int], Any] = {}
        self.vars: dict[tuple[int, int], ODVariable] = {}
        for obj in od.values():
            for var in (obj.values() if not isinstance(obj, ODVariable) else (obj,)):
                key = (var.index, var.subindex)
                self.vars[key] = var
                self.defaults[key] = var.value if var.value is not None else var.default
        self.values = dict(self.defaults)
        self.rpdo_numbers = [n for n in range(1, 513) if eds.RPDO_COM + n - 1 in od]
        self.tpdo_numbers = [n for n in range(1, 513) if eds.TPDO_COM + n - 1 in od]

    def __getitem__(self, key: tuple[int, int]) -> Any:
        return self.values[key]

    def get(self, index: int, sub: int = 0) -> Any:
        return self.values[(index, sub)]

    def var(self, index: int, sub: int = 0) -> ODVariable | None:
        return self.vars.get((index, sub))

    def reset(self, lo: int = 0x0000, hi: int = 0xFFFF) -> list[tuple[int, int]]:
        """Objects lo..hi back to their defaults; returns the keys reset."""
        keys = [k for k in self.values if lo <= k[0] <= hi]
        for k in keys:
            self.values[k] = self.defaults[k]
        return keys

    # ------------------------------------------------------------------ PDOs

    @staticmethod
    def com_index(kind: str, number: int) -> int:
        return (eds.RPDO_COM if kind == "RPDO" else eds.TPDO_COM) + number - 1

    @staticmethod
    def map_index(kind: str, number: int) -> int:
        return (eds.RPDO_MAP if kind == "RPDO" else eds.TPDO_MAP) + number - 1

    def pdo_valid(self, kind: str, number: int) -> bool:
        return not self.get(self.com_index(kind, number), 1) & eds.PDO_DISABLED

    def mapping(self, kind: str, number: int) -> list[MappingEntry]:
        m = self.map_index(kind, number)
        return [MappingEntry.from_raw(self.get(m, i)) for i in range(1, self.get(m, 0) + 1)]

    def check_mapping(self, kind: str, entries: list[MappingEntry]) -> None:
        """Abort 0x06020000 (no such object), 0x06040041 (cannot be mapped: not mappable,
        wrong direction, part of an object) or 0x06040042 (more than 64 bits)."""
        bits = 0
        for e in entries:
            var = self.var(e.index, e.sub)
            if var is None:
                raise abort(ABORT_NO_OBJECT)
            direction = var.writable if kind == "RPDO" else var.readable
            if not (var.pdo_mappable and direction and var.data_type in DATA_TYPES
                    and e.bits == DATA_TYPES[var.data_type][1]):
                raise abort(ABORT_CANNOT_MAP)
            bits += e.bits
        if bits > MAX_PDO_BITS:
            raise abort(ABORT_PDO_LENGTH)

    def channel(self, kind: str, number: int) -> PdoChannel | None:
        """The valid PDO's channel (None if not valid or mapping nothing)."""
        if not self.pdo_valid(kind, number):
            return None
        entries = self.mapping(kind, number)
        if not entries:
            return None
        com = self.com_index(kind, number)
        types = [self.vars[(e.index, e.sub)].data_type for e in entries]
        codec = PdoCodec(f"{kind}{number}", entries, types)
        return PdoChannel(kind, number, self.get(com, 1) & COB_ID_MASK, self.get(com, 2), codec,
                          tuple((e.index, e.sub) for e in entries))

    def channels(self) -> Iterator[PdoChannel]:
        for kind, numbers in (("RPDO", self.rpdo_numbers), ("TPDO", self.tpdo_numbers)):
            for n in numbers:
                ch = self.channel(kind, n)
                if ch is not None:
                    yield ch

    def _pdo_of(self, index: int) -> tuple[str, int, bool] | None:
        """(kind, number, is_mapping) of a PDO parameter index."""
        for kind, com, mp in (("RPDO", eds.RPDO_COM, eds.RPDO_MAP),
                              ("TPDO", eds.TPDO_COM, eds.TPDO_MAP)):
            if com <= index < com + 0x200:
                return kind, index - com + 1, False
            if mp <= index < mp + 0x200:
                return kind, index - mp + 1, True
        return None

    # ------------------------------------------------------------------ writes

    def check_write(self, index: int, sub: int, value: Any, enabled: bool) -> None:
        """Raise `SdoAbortedError` unless writing `value` to index:sub is allowed now
        (`enabled`: the drive is in OPERATION ENABLED)."""
        if enabled and index in FIXED_WHILE_ENABLED:
            raise abort(ABORT_DEVICE_STATE)
        pdo = self._pdo_of(index)
        if pdo is not None:
            self._check_pdo_write(*pdo, sub, value)
        elif index == eds.MODES:
            if value not in (0, cia402.MODE_CST):
                raise abort(ABORT_VALUE_RANGE)
            if enabled and value != cia402.MODE_CST:
                raise abort(ABORT_DEVICE_STATE)
        elif index == eds.INTERPOLATION_PERIOD:
            if sub == 1 and value < 1:
                raise abort(ABORT_TOO_LOW)
            if sub == 2 and not -6 <= value <= 0:
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.CYCLE_PERIOD:
            if value < MIN_CYCLE_US:
                raise abort(ABORT_TOO_LOW)
        elif index == eds.QUICK_STOP_OPTION:
            if value not in cia402.QUICK_STOP_OPTIONS:
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.FAULT_REACTION_OPTION:
            if value not in cia402.FAULT_REACTION_OPTIONS:
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.MAX_TORQUE:
            if value < 1:
                raise abort(ABORT_TOO_LOW)
            if value > cia402.INT16_MAX:
                raise abort(ABORT_TOO_HIGH)
        elif index in POSITIVE:
            if value < 1:
                raise abort(ABORT_TOO_LOW)
        elif index == eds.FORCE_PER_TORQUE:
            if not (math.isfinite(value) and value > 0):
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.SYNC_COB_ID:
            if value & ~COB_ID_MASK or not value:  # consumer only, 11-bit
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.EMCY_COB_ID:
            if value & ~(COB_ID_MASK | eds.PDO_DISABLED) or not value & COB_ID_MASK:
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.SYNC_OVERFLOW:
            if value == 1 or value > cob.SYNC_COUNTER_MAX:
                raise abort(ABORT_VALUE_RANGE)
        elif index == eds.HEARTBEAT_CONSUMER and sub >= 1:
            try:
                entry = ConsumerEntry.parse(value)
            except ValueError:
                raise abort(ABORT_VALUE_RANGE) from None
            if entry.time_ms and not entry.used:  # a time for node-ID 0 or above 127
                raise abort(ABORT_VALUE_RANGE)
            if entry.used and entry.node_id == self.node_id:
                raise abort(ABORT_INCOMPATIBLE)
        elif index == eds.ERROR_HISTORY and sub == 0 and value != 0:
            raise abort(ABORT_VALUE_RANGE)  # only 0: clear the history

    def _check_pdo_write(self, kind: str, number: int, is_map: bool, sub: int,
                         value: int) -> None:
        valid = self.pdo_valid(kind, number)
        if is_map:
            if valid:
                raise abort(ABORT_DEVICE_STATE)
            if sub == 0:
                if value > 8:
                    raise abort(ABORT_PDO_LENGTH)
                m = self.map_index(kind, number)
                self.check_mapping(kind, [MappingEntry.from_raw(self.get(m, i))
                                          for i in range(1, value + 1)])
            elif self.get(self.map_index(kind, number), 0) != 0:
                raise abort(ABORT_DEVICE_STATE)
            return
        if sub == 1:
            if value & EXTENDED_FRAME or value & ~(COB_ID_MASK | RTR_NOT_ALLOWED
                                                   | eds.PDO_DISABLED | EXTENDED_FRAME):
                raise abort(ABORT_VALUE_RANGE)  # 11-bit identifiers only
            if not value & COB_ID_MASK:
                raise abort(ABORT_VALUE_RANGE)
            becomes_valid = not value & eds.PDO_DISABLED
            current = self.get(self.com_index(kind, number), 1)
            if valid and becomes_valid and (value ^ current) & COB_ID_MASK:
                raise abort(ABORT_VALUE_RANGE)  # the COB-ID changes only while not valid
            if becomes_valid and not self.mapping(kind, number):
                raise abort(ABORT_INCOMPATIBLE)  # a valid PDO must map something
        elif sub == 2:
            if valid:
                raise abort(ABORT_DEVICE_STATE)
            if value not in (RPDO_TYPES if kind == "RPDO" else TPDO_TYPES):
                raise abort(ABORT_VALUE_RANGE)
