"""The project's EDS (``dbc/friction_hil_cia402.eds``) and the process data of cyclic
synchronous torque: which objects the PDOs carry, as codecs built from an object
dictionary.

The EDS describes the emulated drive (`plant_emulator.drives.cia402.device`); the master
configures any CiA 402 drive, emulated or real, with `CST_PDOS` (RPDO1 controlword + target
torque; TPDO1 statusword + position actual; TPDO2 velocity actual + torque actual;
transmission type 1: every SYNC), which are also the EDS's defaults.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller.bus.canopen.cia402 import AxisScaling
from controller.bus.canopen.pdo import MappingEntry, PdoCodec
from controller.bus.own.dbc import data_file
from controller.bus.own.schedule import PeriodicFrame

if TYPE_CHECKING:
    import canopen

EDS_NAME = "friction_hil_cia402.eds"

CONTROLWORD, STATUSWORD = 0x6040, 0x6041
POSITION_ACTUAL, VELOCITY_ACTUAL = 0x6064, 0x606C
TARGET_TORQUE, TORQUE_ACTUAL = 0x6071, 0x6077
MAX_TORQUE, RATED_TORQUE = 0x6072, 0x6076
MODES, MODES_DISPLAY, SUPPORTED_MODES = 0x6060, 0x6061, 0x6502
INTERPOLATION_PERIOD = 0x60C2
ERROR_CODE, QUICK_STOP_OPTION, FAULT_REACTION_OPTION = 0x603F, 0x605A, 0x605E
QUICK_STOP_DECELERATION = 0x6085
DEVICE_TYPE, ERROR_REGISTER, ERROR_HISTORY = 0x1000, 0x1001, 0x1003
SYNC_COB_ID, CYCLE_PERIOD, EMCY_COB_ID, SYNC_OVERFLOW = 0x1005, 0x1006, 0x1014, 0x1019
HEARTBEAT_CONSUMER, HEARTBEAT_PRODUCER = 0x1016, 0x1017
#: Manufacturer objects of this EDS: the axis scaling and the drive's supervision.
INCREMENTS_PER_M, FORCE_PER_TORQUE = 0x2000, 0x2001
RPDO_TIMEOUT_PERIODS, SYNC_LOSS_PERIODS, CYCLE_DIAGNOSTICS = 0x2002, 0x2003, 0x2010
STANDSTILL_WINDOW = 0x2004  # |velocity| [increments/s] at which a stop ramp has ended
RPDO_COM, RPDO_MAP, TPDO_COM, TPDO_MAP = 0x1400, 0x1600, 0x1800, 0x1A00
#: Transmission type 1: a TPDO goes out on every SYNC; an RPDO acts at the next SYNC.
SYNCHRONOUS = 1
PDO_DISABLED = 1 << 31


@dataclass(frozen=True)
class PdoLayout:
    """One PDO of the cyclic exchange: RPDO or TPDO number and its mapped objects."""

    kind: str  # "RPDO" (master -> drive) or "TPDO" (drive -> master)
    number: int
    entries: tuple[MappingEntry, ...]

    @property
    def name(self) -> str:
        return f"{self.kind}{self.number}"

    @property
    def com_index(self) -> int:
        return (RPDO_COM if self.kind == "RPDO" else TPDO_COM) + self.number - 1

    @property
    def map_index(self) -> int:
        return (RPDO_MAP if self.kind == "RPDO" else TPDO_MAP) + self.number - 1


CST_PDOS: tuple[PdoLayout, ...] = (
    PdoLayout("RPDO", 1, (MappingEntry(CONTROLWORD, 0, 16), MappingEntry(TARGET_TORQUE, 0, 16))),
    PdoLayout("TPDO", 1, (MappingEntry(STATUSWORD, 0, 16),
                          MappingEntry(POSITION_ACTUAL, 0, 32))),
    PdoLayout("TPDO", 2, (MappingEntry(VELOCITY_ACTUAL, 0, 32),
                          MappingEntry(TORQUE_ACTUAL, 0, 16))),
)


def eds_path() -> Path:
    """The EDS: package data (``controller/dbc/``) when installed, else ``<repo>/dbc/``."""
    return data_file(EDS_NAME)


def load_od(path: str | Path | None = None, node_id: int | None = None
            ) -> canopen.ObjectDictionary:
    """The object dictionary of an EDS (default: this project's) for `node_id`."""
    import canopen  # the setup path only: the cyclic path uses the codecs

    return canopen.import_od(str(path or eds_path()), node_id)


def data_type(od: Any, index: int, sub: int = 0) -> int:
    """The CiA 301 data type of an object (sub-index 0 of a plain variable)."""
    obj = od[index]
    if hasattr(obj, "subindices"):
        obj = obj[sub]
    return int(obj.data_type)


def codec(od: Any, layout: PdoLayout) -> PdoCodec:
    """The precompiled codec of `layout` against the data types of `od`."""
    return PdoCodec(layout.name, layout.entries,
                    [data_type(od, e.index, e.sub) for e in layout.entries])


def default_value(od: Any, index: int, sub: int = 0) -> Any:
    obj = od[index]
    if hasattr(obj, "subindices"):
        obj = obj[sub]
    return obj.value if obj.value is not None else obj.default


def default_scaling(od: Any) -> AxisScaling:
    """The axis scaling an EDS declares (0x2000, 0x6076, 0x2001, 0x6072 defaults)."""
    return AxisScaling(int(default_value(od, INCREMENTS_PER_M)),
                       int(default_value(od, RATED_TORQUE)),
                       float(default_value(od, FORCE_PER_TORQUE)),
                       int(default_value(od, MAX_TORQUE)))


def cst_schedule(heartbeat_periods: int, sync_counter: bool = True
                 ) -> tuple[PeriodicFrame, ...]:
    """The frames of one CST cycle for bus-load figures: SYNC (with its counter byte),
    the CST_PDOS, and both heartbeats every `heartbeat_periods` cycles (phases apart)."""
    cycle = [PeriodicFrame("SYNC", 1 if sync_counter else 0)]
    cycle += [PeriodicFrame(layout.name, sum(e.bits for e in layout.entries) // 8)
              for layout in CST_PDOS]
    period = max(1, heartbeat_periods)
    cycle += [PeriodicFrame(f"HEARTBEAT[{who}]", 1, period, phase % period)
              for phase, who in ((0, "drive"), (period // 2, "master"))]
    return tuple(cycle)
