"""The CiA 301 side of the emulated drive: the canopen library's LocalNode (SDO server and
object dictionary from the EDS) on a network without a notifier, the NMT states with the
boot-up message and the heartbeat producer (0x1017), the heartbeat consumer (0x1016),
EMCY with the error register (0x1001) and history (0x1003), and the PDO channels of the
current configuration. The device profile (`device.Cia402Device`) builds on it through
the hooks `tick`, `enabled`, `written` and `configured`.

canopen's NmtSlave does not run the reset / boot-up sequence itself; `nmt_to` does, with
`NmtSlave.send_command`, so its heartbeat producer (``bus.send_periodic``) follows the
state. NMT frames never reach canopen: the drive's loop decodes them.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import canopen
from canopen.nmt import COMMAND_TO_STATE
from canopen.sdo import SdoAbortedError

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cob import NmtCommand, NmtState
from controller.bus.canopen.heartbeat import ConsumerEntry
from plant_emulator.drives.cia402.objects import COB_ID_MASK, DriveObjects, PdoChannel

Send = Callable[[int, bytes], None]
_TICK = struct.Struct("<i")
SDO_ABORT = 0x80  # server command specifier of an abort


@dataclass(frozen=True)
class EmcyEvent:
    """An emergency message: tick (-1 before the plant clock), code, register, meaning."""

    tick: int
    code: int
    register: int
    text: str


@dataclass(frozen=True)
class NmtEvent:
    """An NMT state entered, with the tick and the command (or "boot")."""

    tick: int
    state: str
    command: str


class SlaveNetwork(canopen.Network):
    """canopen's Network without its notifier: the drive's loop reads the bus, and every
    frame canopen sends (SDO responses, boot-up) goes through `send`; periodic frames
    (the heartbeat producer) use the bus's own periodic send (none without a bus)."""

    def __init__(self, bus: Any, send: Send) -> None:
        super().__init__(bus)
        self._send = send

    def send_message(self, can_id: int, data: Any, remote: bool = False) -> None:
        self._send(can_id, bytes(data))

    def send_periodic(self, can_id: int, data: Any, period: float, remote: bool = False
                      ) -> Any:
        if self.bus is None:
            return _NoTask()
        return super().send_periodic(can_id, data, period, remote)


class _NoTask:
    def stop(self) -> None: ...
    def update(self, data: bytes) -> None: ...


class CanopenSlave:
    """A CANopen slave on a bus it does not read itself: `on_sdo` per SDO request,
    `nmt_to` for NMT, `on_heartbeat` per heartbeat of the watched node."""

    def __init__(self, node_id: int, od: Any, send: Send, bus: Any = None,
                 log: logging.Logger | None = None) -> None:
        self.node_id, self.send = node_id, send
        self.log = log or logging.getLogger("drive")
        self.objects = DriveObjects(od, node_id)
        self.node = canopen.LocalNode(node_id, od)
        self.network = SlaveNetwork(bus, self._send_counted)
        self.network.add_node(self.node)
        self.node.add_write_callback(self._on_sdo_write)
        self.node.add_read_callback(self._on_sdo_read)
        self.sdo_tx_id = cob.SDO_TX_BASE + node_id
        self.tx_counts: dict[str, int] = {}
        self.nmt = NmtState.BOOT_UP
        self.nmt_events: list[NmtEvent] = []
        self.error_code = self.error_register = 0
        self.history: list[int] = []  # 0x1003, newest first
        self.emcy: list[EmcyEvent] = []
        self.hb_node, self.hb_ms = 0, 0  # the heartbeat consumer (0x1016:1)
        self.hb_last_ns: int | None = None  # None: not armed (no heartbeat yet)
        self.sdo_requests = self.sdo_aborts = 0
        self.config_version = 0
        self.rpdos: dict[int, PdoChannel] = {}
        self.tpdos: list[PdoChannel] = []
        self.tpdo_due: list[int] = []
        self._tpdo_names: list[str] = []
        #: Objects served live by SDO (index, sub) -> value; the profile adds its own.
        self.live: dict[tuple[int, int], Callable[[], Any]] = {
            (eds.ERROR_CODE, 0): lambda: self.error_code,
            (eds.ERROR_REGISTER, 0): lambda: self.error_register,
            (eds.ERROR_HISTORY, 0): lambda: len(self.history),
        }
        for i in range(1, 9):
            self.live[(eds.ERROR_HISTORY, i)] = lambda i=i: (self.history[i - 1] if
                                                             i <= len(self.history) else 0)

    # ------------------------------------------------------------------ hooks

    def tick(self) -> int:
        """The tick events are stamped with (-1: none)."""
        return -1

    def enabled(self) -> bool:
        """Whether the device runs its loop (objects of the cycle are then fixed)."""
        return False

    def written(self, index: int, sub: int, value: Any) -> None:
        """An SDO write that passed the checks, before it is stored."""

    def configured(self) -> None:
        """After `configure`: the profile rebuilds what it derives from the objects."""

    # ------------------------------------------------------------------ configuration

    def configure(self) -> None:
        """Rebuild what the objects define: COB-IDs, PDO channels, the consumer."""
        o = self.objects
        self.sync_id = o.get(eds.SYNC_COB_ID) & COB_ID_MASK
        emcy = o.get(eds.EMCY_COB_ID)
        self.emcy_id = None if emcy & eds.PDO_DISABLED else emcy & COB_ID_MASK
        channels = list(o.channels())
        self.rpdos = {ch.cob_id: ch for ch in channels if ch.kind == "RPDO"}
        self.tpdos = [ch for ch in channels if ch.kind == "TPDO"]
        self.tpdo_due = [0] * len(self.tpdos)
        self._tpdo_names = [ch.name for ch in self.tpdos]
        hb = ConsumerEntry.parse(o.get(eds.HEARTBEAT_CONSUMER, 1))
        node, ms = (hb.node_id, hb.time_ms) if hb.used else (0, 0)
        if (node, ms) != (self.hb_node, self.hb_ms):
            self.hb_node, self.hb_ms, self.hb_last_ns = node, ms, None
        self.configured()
        self.config_version += 1

    def reset_objects(self, lo: int = 0x0000, hi: int = 0xFFFF) -> None:
        """Objects lo..hi back to the EDS defaults (what SDO wrote is forgotten)."""
        for index in [i for i in self.node.data_store if lo <= i <= hi]:
            del self.node.data_store[index]
        self.objects.reset(lo, hi)
        if lo <= eds.ERROR_HISTORY <= hi:
            self.history.clear()
        self.configure()

    def own_ids(self) -> set[int]:
        """COB-IDs this node transmits (the udp transport echoes them)."""
        ids = {ch.cob_id for ch in self.tpdos} | {self.sdo_tx_id,
                                                 cob.heartbeat_id(self.node_id)}
        return ids | ({self.emcy_id} if self.emcy_id is not None else set())

    # ------------------------------------------------------------------ frames out

    def _send_counted(self, can_id: int, data: bytes) -> None:
        """canopen's frames: SDO responses (aborts counted and logged), boot-up."""
        if can_id == self.sdo_tx_id:
            name = "SDO"
            if data and data[0] == SDO_ABORT:
                self.sdo_aborts += 1
                code = int.from_bytes(data[4:8], "little")
                self.log.warning("drive: SDO abort 0x%08X for 0x%04X:%02X (%s)", code,
                                 int.from_bytes(data[1:3], "little"), data[3],
                                 SdoAbortedError.CODES.get(code, "?"))
        else:
            name = "BOOTUP" if can_id == cob.heartbeat_id(self.node_id) else f"0x{can_id:03X}"
        self.count(name)
        self.send(can_id, data)

    def count(self, name: str) -> None:
        self.tx_counts[name] = self.tx_counts.get(name, 0) + 1

    def send_tpdos(self, values: list[Callable[[], tuple[Any, ...]]]) -> None:
        """The TPDOs due at this SYNC (transmission type n: every n-th SYNC)."""
        due, counts = self.tpdo_due, self.tx_counts
        for i, ch in enumerate(self.tpdos):
            due[i] += 1
            if due[i] >= ch.trans_type:
                due[i] = 0
                self.send(ch.cob_id, ch.codec.encode(*values[i]()))
                name = self._tpdo_names[i]
                counts[name] = counts.get(name, 0) + 1

    def error(self, code: int) -> None:
        """A new error: 0x603F, 0x1001 (generic, communication), 0x1003, then EMCY."""
        self.error_code = code
        self.error_register |= cob.ERROR_REGISTER_GENERIC | cob.ERROR_REGISTER_COMMUNICATION
        self.history = [code, *self.history][:8]

    def send_emcy(self, code: int, force: bool = False) -> None:
        """EMCY (0x1014) with 0x1001 and the tick (int32) as manufacturer bytes; sent in
        PRE-OPERATIONAL and OPERATIONAL (or `force`d), always recorded."""
        tick = self.tick()
        self.emcy.append(EmcyEvent(tick, code, self.error_register, cia402.error_text(code)))
        if self.emcy_id is None or not (force or self.nmt in (NmtState.PRE_OPERATIONAL,
                                                              NmtState.OPERATIONAL)):
            return
        extra = _TICK.pack(tick) + b"\0"
        self.send(self.emcy_id, cob.Emcy(code, self.error_register, extra).encode())
        self.count("EMCY")

    # ------------------------------------------------------------------ NMT

    def nmt_to(self, cmd: NmtCommand, why: str) -> None:
        """Enter the state of `cmd`; a reset sends the boot-up message, then enters
        PRE-OPERATIONAL (the heartbeat producer restarts with 0x1017)."""
        if COMMAND_TO_STATE.get(int(cmd)) == int(self.nmt) != 0:
            return  # already there
        if cmd in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self.node.nmt.send_command(int(cmd))  # state 0: the boot-up message
            self.nmt_events.append(NmtEvent(self.tick(), "BOOT_UP", why))
            cmd = NmtCommand.ENTER_PRE_OPERATIONAL
        self.node.nmt.send_command(int(cmd))
        self.nmt = NmtState(self.node.nmt._state)
        self.nmt_events.append(NmtEvent(self.tick(), self.nmt.name, why))
        self.log.info("drive: NMT %s (%s)", self.nmt.name, why)
        if self.nmt is NmtState.OPERATIONAL:
            self.tpdo_due = [0] * len(self.tpdos)

    # ------------------------------------------------------------------ SDO

    def on_sdo(self, data: bytes, timestamp: float) -> None:
        """An SDO request: LocalNode's SdoServer answers (through `send`)."""
        self.sdo_requests += 1
        self.network.notify(self.node.sdo.rx_cobid, bytearray(data), timestamp)

    def _on_sdo_read(self, index: int, subindex: int, od: Any) -> Any:
        """Live values, else the decoded value (written by SDO or by an RPDO)."""
        f = self.live.get((index, subindex))
        return f() if f is not None else self.objects.values.get((index, subindex))

    def _on_sdo_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        self.objects.check_write(index, subindex, value, self.enabled())
        self.written(index, subindex, value)
        if index == eds.ERROR_HISTORY:
            self.history.clear()  # 0 written to sub 0 (the only value accepted)
        self.objects.values[(index, subindex)] = value
        if index < 0x2000 or index in (eds.INCREMENTS_PER_M, eds.FORCE_PER_TORQUE,
                                       eds.RATED_TORQUE, eds.MAX_TORQUE):
            self.configure()

    # ------------------------------------------------------------------ heartbeat

    def on_heartbeat(self, now: int) -> None:
        """A heartbeat (or boot-up) of the watched node: arms / feeds the consumer."""
        if self.hb_ms:
            self.hb_last_ns = now

    def heartbeat_deadline(self) -> int | None:
        if self.hb_ms and self.hb_last_ns is not None:
            return self.hb_last_ns + self.hb_ms * 1_000_000
        return None

    def heartbeat_lost(self, now: int) -> bool:
        """True once when the watched node's heartbeat is overdue (then disarmed until
        its next heartbeat)."""
        due = self.heartbeat_deadline()
        if due is None or now <= due:
            return False
        self.hb_last_ns = None
        return True
