"""Bringing a CiA 402 drive into cyclic synchronous torque with the canopen library: NMT
reset and boot-up, identity and mode checks, PDO mapping, cycle and heartbeat objects, all
by SDO before the cycle starts (`configure`). Each step that the drive refuses raises
`DriveError` naming the object, the value and the drive's answer.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cia402 import AxisScaling
from controller.bus.canopen.heartbeat import ConsumerEntry
from controller.bus.canopen.pdo import PdoCodec
from controller.drives.base import DriveError
from controller.runtime.timing import LOCKSTEP_WINDOW_S

log = logging.getLogger("controller")
#: CiA 402 0x6007 abort connection option code: 1 = fault signal (the fault reaction).
ABORT_CONNECTION, ABORT_FAULT = 0x6007, 1
MAX_HEARTBEAT_MS = 65535  # CiA 301 heartbeat times are 16-bit milliseconds


@dataclass(frozen=True)
class Cia402Settings:
    """How the master runs one CiA 402 drive.

    node_id: the drive's CANopen node id; eds: its EDS (None: this project's emulated
    drive); scaling: the axis units (None: the EDS's 0x2000 / 0x2001 / 0x6076); the drive's
    torque limit 0x6072 is written from the node's force limit. Heartbeats [ms]: the
    drive produces every `drive_heartbeat_ms` (0x1017) and the master faults after
    `drive_heartbeat_timeout_ms` without one; the master produces every
    `master_heartbeat_ms` on 0x700 + master_id and the drive faults after
    `master_heartbeat_timeout_ms` (its 0x1016). torque_tolerance_n: how far the torque
    the drive reports (0x6077 in TPDO2) may be from the master's command before it is a
    fault (another RPDO, a lifted 0x6072, a drive not following). fault_reset: reset a
    drive found in FAULT (else the run refuses to start). lockstep: the master sends
    each SYNC after its command (deterministic); else SYNC is periodic, timed by the
    interface (SocketCAN: the kernel's broadcast manager). In lockstep every wall-clock
    window of the session (both heartbeat timeouts, boot-up, set-up and state-machine
    steps, SDO answers, the shutdown) is at least `lockstep_timeout_s` (`window`): a slow
    machine is not a fault.
    """

    node_id: int
    eds: Path | None = None
    master_id: int = 127
    scaling: AxisScaling | None = None
    drive_heartbeat_ms: int = 100
    drive_heartbeat_timeout_ms: int = 350
    master_heartbeat_ms: int = 100
    master_heartbeat_timeout_ms: int = 350
    rpdo_timeout_periods: int = 10
    sync_counter: bool = True
    fault_reset: bool = False
    lockstep: bool = False
    boot_timeout_s: float = 5.0
    step_timeout_s: float = 1.0  # per state-machine step and for 0x6061 to confirm
    lockstep_timeout_s: float = LOCKSTEP_WINDOW_S
    torque_tolerance_n: float = 1.0  # |torque actual 0x6077 - the command| allowed [N]

    def __post_init__(self) -> None:
        cob.check_node_id(self.node_id)
        cob.check_node_id(self.master_id)
        if self.master_id == self.node_id:
            raise ValueError(f"master id {self.master_id} must differ from the drive's")
        for name in ("drive_heartbeat_ms", "drive_heartbeat_timeout_ms",
                     "master_heartbeat_ms", "master_heartbeat_timeout_ms"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 1 <= value <= MAX_HEARTBEAT_MS):
                raise ValueError(f"{name} must be an integer in 1..65535 ms, got {value!r}")
        if self.drive_heartbeat_timeout_ms <= self.drive_heartbeat_ms or \
                self.master_heartbeat_timeout_ms <= self.master_heartbeat_ms:
            raise ValueError("a heartbeat timeout must be longer than its period")
        if not 1 <= self.rpdo_timeout_periods <= 255:
            raise ValueError(f"rpdo_timeout_periods must be in 1..255, got "
                             f"{self.rpdo_timeout_periods!r}")
        if not (math.isfinite(self.torque_tolerance_n) and self.torque_tolerance_n > 0):
            raise ValueError(f"torque tolerance must be a finite force > 0 N, got "
                             f"{self.torque_tolerance_n!r}")
        for name in ("boot_timeout_s", "step_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 60):
                raise ValueError(f"{name} must be in (0, 60] s, got {value!r}")
        if not (math.isfinite(self.lockstep_timeout_s) and
                0 < self.lockstep_timeout_s <= MAX_HEARTBEAT_MS / 1e3):
            raise ValueError(f"lockstep timeout must be in (0, {MAX_HEARTBEAT_MS / 1e3:g}] s "
                             f"(the 16-bit heartbeat consumer time), got "
                             f"{self.lockstep_timeout_s!r}")

    def window(self, seconds: float) -> float:
        """A wall-clock supervision window: as set in real time, at least the lockstep
        timeout in lockstep."""
        return max(seconds, self.lockstep_timeout_s) if self.lockstep else seconds

    @property
    def drive_heartbeat_window_ms(self) -> int:
        """How long the master waits for the drive's heartbeat."""
        return round(self.window(self.drive_heartbeat_timeout_ms / 1e3) * 1e3)

    @property
    def master_heartbeat_window_ms(self) -> int:
        """The consumer time written to the drive's 0x1016."""
        return min(MAX_HEARTBEAT_MS,
                   round(self.window(self.master_heartbeat_timeout_ms / 1e3) * 1e3))

    def object_dictionary(self) -> Any:
        """The drive's object dictionary from its EDS (ValueError if it cannot be read)."""
        try:
            return eds.load_od(self.eds, self.node_id)
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"cannot read the EDS {self.eds or eds.eds_path()}: {exc}") \
                from exc

    def axis_scaling(self, od: Any, force_limit: float) -> AxisScaling:
        """The scaling the master uses: the settings' or the EDS's, with the torque limit
        one per mille above the force limit (the node's LIMIT_FORCE trips first; the drive
        saturates at 0x6072 as a second line)."""
        base = self.scaling
        if base is None:
            missing = [f"0x{i:04X}" for i in (eds.INCREMENTS_PER_M, eds.FORCE_PER_TORQUE,
                                              eds.RATED_TORQUE) if i not in od]
            if missing:
                raise ValueError(f"the EDS has no {', '.join(missing)}: give the axis "
                                 "scaling (increments per metre, force per unit torque, "
                                 "rated torque) in the axis configuration")
            base = eds.default_scaling(od)
        permille = math.floor(force_limit / base.newton_per_permille) + 1
        if permille > cia402.INT16_MAX:
            raise ValueError(f"force limit {force_limit:g} N is {permille} per mille of the "
                             f"rated torque, beyond 0x6071's {cia402.INT16_MAX}")
        return AxisScaling(base.increments_per_m, base.rated_torque_mnm,
                           base.force_per_torque, permille)


@dataclass(frozen=True)
class Configured:
    """What `configure` established: the codecs of the cyclic PDOs, their COB-IDs, the
    scaling, and whether SYNC carries a counter (its overflow value, 0: none)."""

    rpdo: PdoCodec
    tpdo1: PdoCodec
    tpdo2: PdoCodec
    rpdo_id: int
    tpdo1_id: int
    tpdo2_id: int
    scaling: AxisScaling
    sync_overflow: int
    statusword: int


def _sdo_error(what: str, exc: Exception) -> DriveError:
    code = getattr(exc, "code", None)
    detail = f"SDO abort 0x{code:08X} ({exc})" if code is not None else f"no answer ({exc})"
    return DriveError(f"{what}: {detail}")


def _read(node: Any, index: int, sub: int | None = None, what: str = "") -> Any:
    import canopen

    try:
        obj = node.sdo[index] if sub is None else node.sdo[index][sub]
        return obj.raw
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError, KeyError) as exc:
        raise _sdo_error(f"reading 0x{index:04X}{'' if sub is None else f':{sub:02X}'} "
                         f"({what})", exc) from exc


def _write(node: Any, index: int, value: Any, sub: int | None = None, what: str = "") -> None:
    import canopen

    try:
        obj = node.sdo[index] if sub is None else node.sdo[index][sub]
        obj.raw = value
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError, KeyError) as exc:
        raise _sdo_error(f"writing 0x{index:04X}{'' if sub is None else f':{sub:02X}'} = "
                         f"{value!r} ({what})", exc) from exc


def _has(od: Any, index: int) -> bool:
    return index in od


def configure(network: Any, node: Any, s: Cia402Settings, dt: float,
              scaling: AxisScaling) -> Configured:
    """Reset communication, wait for the boot-up, check identity and CST, write the
    cycle, heartbeat, torque limit and PDO objects, set mode 10 and see it confirmed
    (0x6061). The drive ends in PRE-OPERATIONAL, its state machine where it was (a
    drive found in FAULT is reset only with `fault_reset`)."""

    od = node.object_dictionary
    node.sdo.RESPONSE_TIMEOUT = s.window(node.sdo.RESPONSE_TIMEOUT)  # canopen's 0.3 s
    log.info("controller: CANopen: NMT reset communication of node %d", s.node_id)
    booted = threading.Event()

    def on_heartbeat(_can_id: int, data: bytes, _timestamp: float) -> None:
        if len(data) == 1 and data[0] == cob.NmtState.BOOT_UP:
            booted.set()

    # listen before the command: the boot-up can come back before canopen's
    # wait_for_bootup() would start waiting (it misses a boot-up that came first)
    network.subscribe(cob.heartbeat_id(s.node_id), on_heartbeat)
    try:
        node.nmt.send_command(int(cob.NmtCommand.RESET_COMMUNICATION))
        if not booted.wait(s.window(s.boot_timeout_s)):
            raise DriveError(f"no boot-up from node {s.node_id} within "
                             f"{s.window(s.boot_timeout_s):g} "
                             "s after NMT reset communication: is the drive powered and on "
                             "this bus, and are its node id and bitrate right?")
    finally:
        network.unsubscribe(cob.heartbeat_id(s.node_id), on_heartbeat)
    device = _read(node, eds.DEVICE_TYPE, what="device type")
    if device & 0xFFFF != 402:
        raise DriveError(f"node {s.node_id} is not a CiA 402 drive: 0x1000 device type = "
                         f"0x{device:08X} (profile {device & 0xFFFF}, expected 402)")
    modes = _read(node, eds.SUPPORTED_MODES, what="supported drive modes")
    if not modes & cia402.SUPPORTED_CST:
        raise DriveError(f"node {s.node_id} does not support cyclic synchronous torque: "
                         f"0x6502 supported drive modes = 0x{modes:08X} (bit 9 clear)")
    rated = _read(node, eds.RATED_TORQUE, what="motor rated torque [mN m]")
    if rated != scaling.rated_torque_mnm:
        raise DriveError(f"0x6076 motor rated torque reads {rated} mN m, the axis "
                         f"configuration says {scaling.rated_torque_mnm}: fix the scaling")
    for index, want, what in ((eds.INCREMENTS_PER_M, scaling.increments_per_m,
                               "encoder increments per metre"),
                              (eds.FORCE_PER_TORQUE, scaling.force_per_torque,
                               "force per unit torque [N/(N m)]")):
        if _has(od, index):
            got = _read(node, index, what=what)
            if not math.isclose(float(got), float(want), rel_tol=1e-6):
                raise DriveError(f"0x{index:04X} {what} reads {got}, the axis "
                                 f"configuration says {want}: fix the scaling")
    value, exponent = cia402.interpolation_period(dt)
    _write(node, eds.INTERPOLATION_PERIOD, value, 1, "interpolation period value")
    _write(node, eds.INTERPOLATION_PERIOD, exponent, 2, "interpolation period index")
    _write(node, eds.CYCLE_PERIOD, round(dt * 1e6), what="communication cycle period [us]")
    overflow = 0
    if s.sync_counter and _has(od, eds.SYNC_OVERFLOW):
        try:
            _write(node, eds.SYNC_OVERFLOW, cob.SYNC_COUNTER_MAX, what="SYNC counter overflow")
            overflow = cob.SYNC_COUNTER_MAX
        except DriveError as exc:
            log.warning("controller: %s; SYNC without a counter", exc)
    _write(node, eds.MAX_TORQUE, scaling.max_torque_permille,
           what="max torque [per mille of rated]")
    _write(node, eds.HEARTBEAT_PRODUCER, s.drive_heartbeat_ms, what="producer heartbeat [ms]")
    _write(node, eds.HEARTBEAT_CONSUMER,
           ConsumerEntry(s.master_id, s.master_heartbeat_window_ms).encode(), 1,
           "consumer heartbeat time (master id << 16 | ms)")
    if _has(od, ABORT_CONNECTION):  # what the drive does when the master's heartbeat stops
        _write(node, ABORT_CONNECTION, ABORT_FAULT, what="abort connection option (fault)")
    if _has(od, eds.RPDO_TIMEOUT_PERIODS):
        _write(node, eds.RPDO_TIMEOUT_PERIODS, s.rpdo_timeout_periods,
               what="RPDO timeout [SYNC periods]")
    codecs = _map_pdos(node, od)
    _write(node, eds.MODES, cia402.MODE_CST, what="modes of operation (CST)")
    end = time.monotonic() + s.window(s.step_timeout_s)
    shown = _read(node, eds.MODES_DISPLAY, what="modes of operation display")
    while shown != cia402.MODE_CST:
        if time.monotonic() > end:
            raise DriveError(f"0x6061 modes of operation display reads {shown} "
                             f"{s.window(s.step_timeout_s):g} s after 0x6060 = "
                             f"{cia402.MODE_CST} (CST)")
        time.sleep(0.01)
        shown = _read(node, eds.MODES_DISPLAY, what="modes of operation display")
    statusword = _read(node, eds.STATUSWORD, what="statusword")
    state = cia402.state_of(statusword)
    if state in (cia402.State.FAULT, cia402.State.FAULT_REACTION_ACTIVE) and not s.fault_reset:
        code = _read(node, eds.ERROR_CODE, what="error code")
        raise DriveError(f"the drive is in {state.label} (statusword 0x{statusword:04X}, "
                         f"0x603F error code 0x{code:04X}: {cia402.error_text(code)}): find "
                         "the cause, then run with --fault-reset to reset it")
    rpdo, tpdo1, tpdo2 = codecs
    return Configured(rpdo, tpdo1, tpdo2, cob.rpdo_id(1, s.node_id), cob.tpdo_id(1, s.node_id),
                      cob.tpdo_id(2, s.node_id), scaling, overflow, statusword)


def _map_pdos(node: Any, od: Any) -> tuple[PdoCodec, PdoCodec, PdoCodec]:
    """Map CST_PDOS (transmission type 1) and disable every other PDO of the drive."""
    import canopen

    wanted = {(layout.kind, layout.number): layout for layout in eds.CST_PDOS}
    try:
        for kind, maps in (("RPDO", node.rpdo.map), ("TPDO", node.tpdo.map)):
            for number, pdo_map in maps.items():
                pdo_map.read()
                layout = wanted.get((kind, number))
                if layout is None:
                    if pdo_map.enabled:
                        pdo_map.enabled = False
                        pdo_map.save()
                    continue
                pdo_map.clear()
                for entry in layout.entries:
                    pdo_map.add_variable(entry.index, entry.sub, entry.bits)
                pdo_map.trans_type = eds.SYNCHRONOUS
                pdo_map.enabled = True
                pdo_map.save()
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        raise _sdo_error("mapping the cyclic PDOs (RPDO1 controlword + target torque, "
                         "TPDO1 statusword + position, TPDO2 velocity + torque)", exc) from exc
    missing = [f"{k}{n}" for k, n in wanted if n not in (node.rpdo.map if k == "RPDO"
                                                            else node.tpdo.map)]
    if missing:
        raise DriveError(f"the drive's EDS has no {', '.join(missing)}")
    rpdo, tpdo1, tpdo2 = (eds.codec(od, layout) for layout in eds.CST_PDOS)
    return rpdo, tpdo1, tpdo2
