"""The plant emulator as a CiA 402 drive, on python-can's `virtual` bus in this process:
the node's loop in a thread, a master in the test (canopen for SDO, raw frames for NMT,
SYNC and PDOs, a python-can reader for what the drive sends)."""

from __future__ import annotations

import itertools
import json
import logging
import math
import statistics
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import NoReturn

import can
import canopen
import pytest

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cia402 import State, state_of
from controller.bus.canopen.cob import NmtCommand
from controller.bus.canopen.pdo import MappingEntry, PdoCodec
from controller.bus.own.frames import Mode
from controller.runtime.records import from_jsonable, read_json
from plant_emulator.drives.cia402.device import (
    RECORD_COLUMNS,
    Cia402Config,
    Cia402Device,
    StateEvent,
)
from plant_emulator.drives.cia402.node import Cia402Node, Cia402Summary, SyncStats
from plant_emulator.drives.own import RECORD_COLUMNS as FRICTION_HIL_COLUMNS
from plant_emulator.drives.own import DriveSummary
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState

NID = 5
MASTER = 0x7F
OD = eds.load_od(node_id=NID)
RPDO1, TPDO1, TPDO2 = (eds.codec(OD, layout) for layout in eds.CST_PDOS)
NPP = eds.default_scaling(OD).newton_per_permille
COL = {name: i for i, name in enumerate(RECORD_COLUMNS)}
TIMING = ("wake_ns", "lateness_ns", "fb_tx_ns", "compute_ns", "cmd_rx_ns")
SDO_TIMEOUT_S = 30.0  # the rig's SDO answers: correctness, not timing


class StoppableNode(Cia402Node):
    """The drive node that a test ends from another thread (`stop_requested`)."""

    stop_requested = False

    def _end(self, now: int) -> str:
        return "stop requested" if self.stop_requested else super()._end(now)


class Rig:
    """The drive node in a thread on a fresh virtual channel, and the master's side."""

    def __init__(self, tmp: Path | None = None, bus: dict[str, object] | None = None,
                 **cfg: object) -> None:
        settings = bus or {"interface": "virtual", "channel": f"cia402-{uuid.uuid4().hex}"}
        self.dbus = can.Bus(**settings)  # type: ignore[arg-type]
        self.bus = can.Bus(**settings)  # type: ignore[arg-type]
        kw = {"mode": "lockstep", "session_exit": False, "idle_exit": 60.0, **cfg}
        self.node = StoppableNode(self.dbus, Cia402Config(NID, **kw))  # type: ignore[arg-type]
        if tmp is not None:
            self.node.open_record(tmp / "drive.csv")
        self.reader = can.BufferedReader()
        self.net = canopen.Network(self.bus)
        self.net.NOTIFIER_CYCLE = 0.05  # a quick disconnect
        self.net.listeners.append(self.reader)
        self.remote = canopen.RemoteNode(NID, OD)
        # canopen's 0.3 s: a loaded CI machine (a hog per core beside the suite) kept the
        # drive thread from answering in time; a lost answer still fails, after this
        self.remote.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        self.net.add_node(self.remote)
        self.net.connect()
        self.seen: list[can.Message] = []
        self.thread = threading.Thread(target=self.node.run, kwargs={"gc_pause": False},
                                       daemon=True)
        self.thread.start()
        self.wait_for(lambda: self.frames(0x700 + NID), "boot-up")

    def close(self) -> None:
        self.node.stop_requested = True
        self.thread.join(10)
        assert not self.thread.is_alive()
        self.net.disconnect()
        self.dbus.shutdown()

    # -------------------------------------------------------------- the master

    def send(self, can_id: int, data: bytes, **kw: object) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                  **kw))  # type: ignore[arg-type]

    def nmt(self, command: NmtCommand) -> None:
        self.send(cob.NMT_ID, cob.nmt_frame(command, NID))
        self.barrier(sdo=command is not NmtCommand.STOP)

    def sdo(self, index: int, sub: int = 0) -> canopen.sdo.Variable:
        obj = self.remote.sdo[index]
        return obj if sub == 0 and not hasattr(obj.od, "subindices") else obj[sub]

    def write(self, index: int, sub: int, value: object) -> None:
        self.sdo(index, sub).raw = value

    def abort_of(self, index: int, sub: int, value: object) -> int | None:
        try:
            self.write(index, sub, value)
        except canopen.SdoAbortedError as exc:
            return exc.code
        return None

    def barrier(self, sdo: bool = True) -> None:
        """Everything sent so far has been handled by the drive (an SDO round trip goes
        through the same receive queue; in STOPPED, where SDO is off, a pause)."""
        if sdo:
            self.remote.sdo.upload(eds.CYCLE_DIAGNOSTICS, 1)
        else:
            time.sleep(0.05)

    def rpdo(self, cw: int, torque: int = 0) -> None:
        self.send(cob.rpdo_id(1, NID), RPDO1.encode(cw, torque))

    def sync(self, counter: int | None = None) -> None:
        self.send(cob.SYNC_ID, cob.sync_data(counter))
        self.barrier()

    def step(self, cw: int | None = None, torque: int = 0) -> dict[str, tuple]:
        """RPDO (if `cw`), SYNC; the TPDOs this SYNC produced, decoded."""
        if cw is not None:
            self.rpdo(cw, torque)
        self.sync()
        out = {}
        for m in self.frames():
            if m.arbitration_id == cob.tpdo_id(1, NID) and len(m.data) == TPDO1.length:
                out["TPDO1"] = TPDO1.decode(m.data)
            elif m.arbitration_id == cob.tpdo_id(2, NID) and len(m.data) == TPDO2.length:
                out["TPDO2"] = TPDO2.decode(m.data)
        return out

    def walk(self) -> None:
        """NMT operational, CST, then the state machine to OPERATION ENABLED (tick 0)."""
        self.write(eds.MODES, 0, cia402.MODE_CST)
        self.nmt(NmtCommand.START)
        for cw in (0x06, 0x07):
            self.step(cw)
        out = self.step(0x0F)
        assert state_of(out["TPDO1"][0]) is State.OPERATION_ENABLED
        assert len(self.node.rows) == 1

    def frames(self, can_id: int | None = None) -> list[can.Message]:
        """Frames the drive sent since the start (new ones drained from the reader)."""
        while (m := self.reader.get_message(0.0)) is not None:
            self.seen.append(m)
        return [m for m in self.seen if can_id is None or m.arbitration_id == can_id]

    def new_frames(self) -> list[can.Message]:
        n = len(self.seen)
        self.frames()
        return self.seen[n:]

    def emcy(self) -> list[cob.Emcy]:
        return [cob.Emcy.decode(bytes(m.data)) for m in self.frames(cob.emcy_id(NID))]

    def state(self) -> State | None:
        return state_of(self.sdo(eds.STATUSWORD).raw)

    def wait_for(self, cond, what: str, timeout: float = 5.0):  # type: ignore[no-untyped-def]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = cond()
            if got:
                return got
            time.sleep(0.005)
        raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def rig(request: pytest.FixtureRequest, tmp_path: Path):  # type: ignore[no-untyped-def]
    """A Rig; ``parametrize("rig", [{Cia402Config fields}], indirect=True)`` sets it up."""
    r = Rig(tmp_path, **getattr(request, "param", {}))
    yield r
    r.close()


def _col(rig: Rig, name: str) -> list:
    return [row[COL[name]] for row in rig.node.rows]


# ------------------------------------------------------------------ NMT, heartbeat


def test_record_columns_extend_the_friction_hil_drives() -> None:
    assert RECORD_COLUMNS[:len(FRICTION_HIL_COLUMNS)] == FRICTION_HIL_COLUMNS
    assert RECORD_COLUMNS[len(FRICTION_HIL_COLUMNS):] == ("statusword", "target_permille",
                                                          "sync_counter")


def _beats(rig: Rig, hb: int, start: int, n: int) -> list[can.Message]:
    """Heartbeats start .. start + n - 1 of the drive, waited for (30 s)."""

    def got() -> list[can.Message] | None:
        beats = rig.frames(hb)[start:start + n]
        return beats if len(beats) == n else None

    return rig.wait_for(got, f"{n} heartbeats", 30.0)


def _median_interval(msgs: list[can.Message]) -> float:
    """The median of the intervals between the frames' send stamps."""
    return statistics.median(b.timestamp - a.timestamp for a, b in itertools.pairwise(msgs))


def test_boot_up_then_pre_operational_with_the_heartbeat_per_0x1017(rig: Rig) -> None:
    hb = cob.heartbeat_id(NID)
    first = rig.frames(hb)[0]
    assert bytes(first.data) == b"\x00"  # boot-up
    assert rig.state() is State.SWITCH_ON_DISABLED  # NOT READY TO SWITCH ON passed by itself
    # the period from the beats' stamps (median interval), not a count in a window of
    # wall-clock time that a starved producer thread on a loaded machine would miss
    beats = _beats(rig, hb, 1, 4)
    assert {bytes(m.data) for m in beats} == {b"\x7f"}
    assert 0.07 <= _median_interval(beats) <= 0.15  # 100 ms
    rig.write(eds.HEARTBEAT_PRODUCER, 0, 20)
    fast = _beats(rig, hb, len(rig.frames(hb)) + 1, 9)  # after the first of the new period
    assert 0.014 <= _median_interval(fast) <= 0.03  # 20 ms
    rig.nmt(NmtCommand.START)
    rig.wait_for(lambda: bytes(rig.frames(hb)[-1].data) == b"\x05", "heartbeat OPERATIONAL")
    rig.nmt(NmtCommand.STOP)
    rig.wait_for(lambda: bytes(rig.frames(hb)[-1].data) == b"\x04", "heartbeat STOPPED")
    rig.remote.sdo.RESPONSE_TIMEOUT = 0.3  # an absence: a short wait is enough
    with pytest.raises(canopen.SdoCommunicationError):  # no SDO in STOPPED
        rig.remote.sdo.upload(eds.STATUSWORD, 0)
    rig.remote.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    rig.send(cob.SYNC_ID, b"")
    rig.rpdo(0x06)
    time.sleep(0.05)
    assert rig.node.rx.ignored.get("sync_in_stopped") == 1
    assert rig.node.rx.ignored.get("pdo_not_operational") == 1
    rig.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    rig.wait_for(lambda: bytes(rig.frames(hb)[-1].data) == b"\x7f", "heartbeat PRE-OP")
    assert rig.state() is State.SWITCH_ON_DISABLED
    assert [e.state for e in rig.node.drive.nmt_events] == [
        "BOOT_UP", "PRE_OPERATIONAL", "OPERATIONAL", "STOPPED", "PRE_OPERATIONAL"]


def test_reset_communication_and_reset_node_restore_their_objects(rig: Rig) -> None:
    rig.write(eds.HEARTBEAT_PRODUCER, 0, 50)
    rig.write(eds.QUICK_STOP_OPTION, 0, 6)
    n_boot = len([m for m in rig.frames(0x705) if m.data == b"\x00"])
    rig.nmt(NmtCommand.RESET_COMMUNICATION)
    assert rig.sdo(eds.HEARTBEAT_PRODUCER).raw == 100
    assert rig.sdo(eds.QUICK_STOP_OPTION).raw == 6  # not a communication object
    rig.nmt(NmtCommand.RESET_NODE)
    assert rig.sdo(eds.QUICK_STOP_OPTION).raw == 2
    boots = [m for m in rig.frames(0x705) if m.data == b"\x00"]
    assert len(boots) == n_boot + 2
    assert [e.state for e in rig.node.drive.nmt_events][-4:] == [
        "BOOT_UP", "PRE_OPERATIONAL", "BOOT_UP", "PRE_OPERATIONAL"]


def test_reset_node_while_moving_keeps_the_axis_where_it_is(rig: Rig) -> None:
    rig.walk()
    for _ in range(20):
        rig.step(0x0F, 1000)  # 10 N
    d = rig.node.drive
    x, v = d.s.x, d.s.v
    assert v > 0.05
    rig.nmt(NmtCommand.RESET_NODE)
    assert rig.state() is State.SWITCH_ON_DISABLED
    assert (d.s.x, d.s.v) == (x, v) and d.torque == 0
    assert [e.state for e in d.states][-2:] == ["NOT READY TO SWITCH ON", "SWITCH ON DISABLED"]
    assert rig.node.exit_code() == 0  # a restart, not a fault


# ------------------------------------------------------------------ SDO


@pytest.mark.parametrize(("index", "sub", "value", "code"), [
    (eds.MODES, 0, 3, 0x06090030),  # only 0 and 10 (CST)
    (eds.INTERPOLATION_PERIOD, 1, 0, 0x06090032),
    (eds.INTERPOLATION_PERIOD, 2, -7, 0x06090030),
    (eds.CYCLE_PERIOD, 0, 99, 0x06090032),
    (eds.QUICK_STOP_OPTION, 0, 3, 0x06090030),
    (eds.FAULT_REACTION_OPTION, 0, 3, 0x06090030),
    (eds.MAX_TORQUE, 0, 0, 0x06090032),
    (eds.MAX_TORQUE, 0, 40000, 0x06090031),
    (eds.STATUSWORD, 0, 0, 0x06010002),  # read only (canopen's own check)
    (eds.TPDO_MAP, 1, 0x60770010, 0x08000022),  # mapping while the PDO is valid
    (eds.TPDO_COM, 2, 2, 0x08000022),  # transmission type while valid
    (eds.TPDO_COM, 1, 0x190, 0x06090030),  # a valid PDO's COB-ID does not change
    (eds.RPDO_COM + 1, 1, 0x305, 0x06040043),  # valid, but it maps nothing
    (eds.HEARTBEAT_CONSUMER, 1, NID << 16 | 100, 0x06040043),  # watching itself
    (eds.SYNC_OVERFLOW, 0, 1, 0x06090030),
], ids=lambda v: f"{v:#x}" if isinstance(v, int) and v > 9 else str(v))
def test_sdo_writes_are_validated(rig: Rig, index: int, sub: int, value: int,
                                  code: int) -> None:
    before = rig.sdo(index, sub).raw
    assert rig.abort_of(index, sub, value) == code
    assert rig.sdo(index, sub).raw == before


def test_cycle_objects_are_fixed_in_operation_enabled(rig: Rig) -> None:
    rig.walk()
    assert rig.abort_of(eds.CYCLE_PERIOD, 0, 2000) == 0x08000022
    assert rig.abort_of(eds.INTERPOLATION_PERIOD, 1, 2) == 0x08000022
    assert rig.abort_of(eds.MODES, 0, 0) == 0x08000022
    assert rig.abort_of(eds.QUICK_STOP_OPTION, 0, 6) is None  # not a cycle object
    rig.step(0x07)  # disable operation: allowed again
    assert rig.abort_of(eds.CYCLE_PERIOD, 0, 2000) is None
    assert rig.node.drive.sdo_aborts == 3


def _remap(rig: Rig, com: int, mapping: int, entries: list[int], trans: int | None = None
           ) -> None:
    cob_id = rig.sdo(com, 1).raw
    rig.write(com, 1, cob_id | eds.PDO_DISABLED)
    if trans is not None:
        rig.write(com, 2, trans)
    rig.write(mapping, 0, 0)
    for i, raw in enumerate(entries, start=1):
        rig.write(mapping, i, raw)
    rig.write(mapping, 0, len(entries))
    rig.write(com, 1, cob_id & 0x7FF)


def test_remapped_pdos_follow_the_new_mapping(rig: Rig) -> None:
    tpdo1 = [0x60410010, 0x60770010, 0x60640020]  # statusword, torque actual, position
    _remap(rig, eds.TPDO_COM, eds.TPDO_MAP, tpdo1)
    _remap(rig, eds.TPDO_COM + 1, eds.TPDO_MAP + 1, [0x606C0020], trans=2)  # every 2nd SYNC
    rpdo1 = [0x60400010, 0x60710010, 0x60600008]  # controlword, target, modes of operation
    _remap(rig, eds.RPDO_COM, eds.RPDO_MAP, rpdo1)
    new_t = PdoCodec("T", [MappingEntry.from_raw(r) for r in tpdo1], [6, 3, 4])
    new_r = PdoCodec("R", [MappingEntry.from_raw(r) for r in rpdo1], [6, 3, 2])
    rig.nmt(NmtCommand.START)
    got = []
    for cw in (0x06, 0x07, 0x0F, 0x0F, 0x0F, 0x0F):
        rig.new_frames()
        rig.send(cob.rpdo_id(1, NID), new_r.encode(cw, 250, cia402.MODE_CST))  # 0x6060 by PDO
        rig.sync()
        got.append(rig.new_frames())
    t1 = [[new_t.decode(m.data) for m in f if m.arbitration_id == 0x185] for f in got]
    t2 = [[m for m in f if m.arbitration_id == 0x285] for f in got]
    assert all(len(f) == 1 for f in t1) and [len(f) for f in t2] == [0, 1, 0, 1, 0, 1]
    assert state_of(t1[2][0][0]) is State.OPERATION_ENABLED and t1[3][0][1] == 250
    assert all(len(f[0].data) == 4 for f in t2 if f)
    assert rig.sdo(eds.MODES_DISPLAY).raw == rig.sdo(eds.MODES).raw == cia402.MODE_CST


@pytest.mark.parametrize(("kind", "raw", "code"), [
    ("RPDO", 0x60410010, 0x06040041),  # statusword is read only: not an RPDO object
    ("TPDO", 0x60410008, 0x06040041),  # part of an object
    ("TPDO", 0x10080008, 0x06040041),  # a string, not PDO-mappable
    ("TPDO", 0x50000010, 0x06020000),  # no such object
])
def test_bad_mappings_are_refused_at_sub0(rig: Rig, kind: str, raw: int, code: int) -> None:
    com, mapping = (eds.RPDO_COM, eds.RPDO_MAP) if kind == "RPDO" else (eds.TPDO_COM,
                                                                       eds.TPDO_MAP)
    rig.write(com, 1, rig.sdo(com, 1).raw | eds.PDO_DISABLED)
    rig.write(mapping, 0, 0)
    rig.write(mapping, 1, raw)
    assert rig.abort_of(mapping, 0, 1) == code
    assert rig.abort_of(mapping, 2, 0x60640020) is None  # sub0 is still 0
    assert rig.abort_of(mapping, 0, 9) == 0x06040042


def test_more_than_64_bits_are_refused_and_entries_need_sub0_zero(rig: Rig) -> None:
    rig.write(eds.TPDO_COM, 1, 0x185 | eds.PDO_DISABLED)
    rig.write(eds.TPDO_MAP, 0, 0)
    for i in (1, 2, 3):
        rig.write(eds.TPDO_MAP, i, 0x60640020)
    assert rig.abort_of(eds.TPDO_MAP, 0, 3) == 0x06040042
    rig.write(eds.TPDO_MAP, 0, 2)
    assert rig.abort_of(eds.TPDO_MAP, 1, 0x60410010) == 0x08000022


# ------------------------------------------------------------------ state machine


def _tpdo_state(out: dict[str, tuple]) -> State | None:
    return state_of(out["TPDO1"][0])


def test_every_transition_of_the_state_machine(rig: Rig) -> None:
    rig.write(eds.MODES, 0, cia402.MODE_CST)
    rig.nmt(NmtCommand.START)
    S = State
    walk = [  # (controlword, expected state after the SYNC), CiA 402 transition numbers
        (0x06, S.READY_TO_SWITCH_ON),  # 2
        (0x00, S.SWITCH_ON_DISABLED),  # 7 (disable voltage)
        (0x06, S.READY_TO_SWITCH_ON),
        (0x02, S.SWITCH_ON_DISABLED),  # 7 (quick stop)
        (0x06, S.READY_TO_SWITCH_ON),
        (0x07, S.SWITCHED_ON),  # 3
        (0x06, S.READY_TO_SWITCH_ON),  # 6
        (0x07, S.SWITCHED_ON),
        (0x00, S.SWITCH_ON_DISABLED),  # 10
        (0x06, S.READY_TO_SWITCH_ON),
        (0x0F, S.OPERATION_ENABLED),  # 3 + 4
        (0x07, S.SWITCHED_ON),  # 5
        (0x0F, S.OPERATION_ENABLED),  # 4
        (0x06, S.READY_TO_SWITCH_ON),  # 8
        (0x0F, S.OPERATION_ENABLED),
        (0x00, S.SWITCH_ON_DISABLED),  # 9
        (0x06, S.READY_TO_SWITCH_ON),
        (0x0F, S.OPERATION_ENABLED),
        (0x02, S.QUICK_STOP_ACTIVE),  # 11
        (0x00, S.SWITCH_ON_DISABLED),  # 12 (disable voltage)
        (0x01, S.SWITCH_ON_DISABLED),  # no command
    ]
    for cw, want in walk:
        out = rig.step(cw)
        sw = out["TPDO1"][0]
        assert state_of(sw) is want, (hex(cw), hex(sw))
        assert sw == cia402.statusword_of(want, follows_target=True)
        assert bool(sw & cia402.Sw.FOLLOWS_TARGET) == (want is S.OPERATION_ENABLED)
    rig.write(eds.QUICK_STOP_OPTION, 0, 6)
    for cw in (0x06, 0x0F, 0x02):
        rig.step(cw)
    assert _tpdo_state(rig.step(0x0F)) is S.OPERATION_ENABLED  # 16 (option 5 / 6)
    assert rig.state() is S.OPERATION_ENABLED  # the SDO view agrees


def test_a_synchronous_rpdo_acts_at_the_next_sync_and_type_255_at_once(rig: Rig) -> None:
    rig.write(eds.MODES, 0, cia402.MODE_CST)
    rig.nmt(NmtCommand.START)
    rig.rpdo(0x06, 300)
    rig.barrier()
    assert rig.state() is State.SWITCH_ON_DISABLED and rig.sdo(eds.TARGET_TORQUE).raw == 0
    rig.sync()
    assert rig.state() is State.READY_TO_SWITCH_ON and rig.sdo(eds.TARGET_TORQUE).raw == 300
    rig.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    rig.write(eds.RPDO_COM, 1, 0x205 | eds.PDO_DISABLED)
    rig.write(eds.RPDO_COM, 2, 255)
    rig.write(eds.RPDO_COM, 1, 0x205)
    rig.nmt(NmtCommand.START)
    rig.rpdo(0x07, -20)
    rig.barrier()
    assert rig.state() is State.SWITCHED_ON and rig.sdo(eds.TARGET_TORQUE).raw == -20
    assert rig.abort_of(eds.RPDO_COM, 2, 250) == 0x08000022  # valid: no change
    rig.write(eds.RPDO_COM, 1, 0x205 | eds.PDO_DISABLED)
    assert rig.abort_of(eds.RPDO_COM, 2, 250) == 0x06090030  # reserved
    assert rig.abort_of(eds.TPDO_COM, 2, 0) == 0x08000022
    rig.write(eds.TPDO_COM, 1, 0x185 | eds.PDO_DISABLED)
    assert rig.abort_of(eds.TPDO_COM, 2, 0) == 0x06090030  # acyclic TPDOs: not supported
    assert rig.abort_of(eds.TPDO_COM, 2, 254) == 0x06090030


def test_torque_only_in_operation_enabled(rig: Rig) -> None:
    rig.write(eds.MODES, 0, cia402.MODE_CST)
    rig.nmt(NmtCommand.START)
    for cw in (0x06, 0x07):
        assert rig.step(cw, 800)["TPDO2"] == (0, 0)  # no torque before enable
    rig.step(0x0F, 800)
    out = rig.step(0x0F, 800)
    assert out["TPDO2"][1] == 800
    assert rig.step(0x07, 800)["TPDO2"][1] == 0  # disable operation: torque off
    assert rig.step(0x07, 800)["TPDO2"][1] == 0
    u = _col(rig, "u_applied")
    assert u == [800 * NPP, 800 * NPP, 0.0, 0.0]
    assert _col(rig, "mode") == [Mode.RUN, Mode.RUN, Mode.INIT, Mode.INIT]


def test_mode_of_operation_must_be_cst_to_enable(rig: Rig) -> None:
    rig.nmt(NmtCommand.START)  # 0x6060 is 0 (no mode) by default
    for cw in (0x06, 0x0F, 0x0F):
        out = rig.step(cw)
    assert _tpdo_state(out) is State.SWITCHED_ON and out["TPDO1"][0] & cia402.Sw.WARNING
    assert rig.node.drive.enable_refusals == 1 and not rig.node.rows
    rig.write(eds.MODES, 0, cia402.MODE_CST)
    out = rig.step(0x0F)
    assert _tpdo_state(out) is State.OPERATION_ENABLED and not out["TPDO1"][0] & \
        cia402.Sw.WARNING


def test_the_target_acts_one_period_later(rig: Rig) -> None:
    """A target sent before SYNC k is the force over [t_k, t_k+1) and the torque actual
    of TPDO k; the row says it answered tick k - 1."""
    rig.walk()
    targets = [120, -340, 0, 77, 1000, -5000, 6000]  # 6000 > 0x6072: limited to 5000
    outs = [rig.step(0x0F, t) for t in targets]
    rows = list(rig.node.rows)[1:]
    for k, (t, out, row) in enumerate(zip(targets, outs, rows, strict=True), start=1):
        applied = max(-5000, min(5000, t))
        assert out["TPDO2"][1] == applied
        assert row[COL["u_applied"]] == applied * NPP and row[COL["tick"]] == k
        assert row[COL["cmd_tick"]] == k - 1 and row[COL["late"]] == 0
        assert row[COL["target_permille"]] == t
    assert outs[-1]["TPDO1"][0] & cia402.Sw.INTERNAL_LIMIT
    pos = outs[-1]["TPDO1"][1]
    assert pos == eds.default_scaling(OD).increments(rig.node.rows[-1][COL["x"]])
    rig.step()  # no RPDO: the target is held, the tick is late
    assert rig.node.rows[-1][COL["late"]] == 1 and rig.node.rows[-1][COL["cmd_tick"]] == 6


# ------------------------------------------------------------------ faults


def _fault_seen(rig: Rig, code: int, *, via_sync: bool = True) -> None:
    """EMCY with `code`, statusword FAULT REACTION ACTIVE then FAULT (TPDOs, when SYNC
    runs), torque 0, the objects that report it."""
    rig.wait_for(lambda: any(e.code == code for e in rig.emcy()), f"EMCY 0x{code:04X}")
    emcy = next(e for e in rig.emcy() if e.code == code)
    assert emcy.register == cob.ERROR_REGISTER_GENERIC | cob.ERROR_REGISTER_COMMUNICATION
    if via_sync:
        for _ in range(300):
            out = rig.step(0x0F, 500)
            if _tpdo_state(out) is State.FAULT:
                assert out["TPDO2"][1] == 0
                break
        states = [state_of(TPDO1.decode(m.data)[0]) for m in rig.frames(0x185)]
        last_enabled = max(i for i, s in enumerate(states) if s is State.OPERATION_ENABLED)
        after = states[last_enabled + 1:]
        reaction = after.index(State.FAULT_REACTION_ACTIVE)
        assert set(after[:reaction]) <= {State.OPERATION_ENABLED}, after
        assert set(after[reaction:]) == {State.FAULT_REACTION_ACTIVE, State.FAULT}, after
        assert after[-1] is State.FAULT
    rig.wait_for(lambda: rig.state() is State.FAULT, "FAULT")
    assert rig.sdo(eds.ERROR_CODE).raw == code and rig.sdo(eds.ERROR_REGISTER).raw == 0x11
    assert rig.sdo(eds.ERROR_HISTORY, 1).raw == code
    row = rig.node.rows[-1]
    assert row[COL["u_applied"]] == 0.0 and row[COL["mode"]] == Mode.FAULT
    assert [e.state for e in rig.node.drive.states if e.cause != "boot (automatic)"][-2:] == [
        "FAULT REACTION ACTIVE", "FAULT"]
    assert rig.node.exit_code() == 1


def _fault_reset(rig: Rig) -> None:
    n = len(rig.emcy())
    rig.step(0x00)
    out = rig.step(0x80)  # the rising edge of bit 7
    assert _tpdo_state(out) is State.SWITCH_ON_DISABLED
    assert [e.code for e in rig.emcy()[n:]] == [0x0000] and rig.emcy()[-1].register == 0
    assert rig.sdo(eds.ERROR_CODE).raw == 0


def test_rpdo_timeout(rig: Rig) -> None:
    rig.walk()
    for _ in range(9):
        rig.step()
    assert not rig.emcy()  # 9 SYNCs without an RPDO: still fine (0x2002 = 10)
    rig.step()
    _fault_seen(rig, cia402.ERR_RPDO_TIMEOUT)
    s = rig.node.summary()
    assert s.sto is not None and s.sto.reason == "rpdo_timeout" and s.sto.tick == 10
    assert s.sto.last_cmd_tick is None and s.faults == 1
    _fault_reset(rig)


def test_rpdo_of_the_wrong_length(rig: Rig) -> None:
    rig.walk()
    rig.step(0x0F, 300)
    rig.send(cob.rpdo_id(1, NID), b"\x0f\x00\x2c")
    rig.barrier()
    assert rig.node.rx.stats.rejected == {"PdoLength": 1}
    _fault_seen(rig, cia402.ERR_PDO_LENGTH)
    rig.node.drive.rearm_requested = True  # SIGUSR1: the drive's reset input
    rig.wait_for(lambda: rig.state() is State.SWITCH_ON_DISABLED, "the reset input")
    assert rig.emcy()[-1].code == 0x0000


@pytest.mark.parametrize("rig", [{"mode": "realtime"}, {"lockstep_timeout": 0.1}],
                         indirect=True, ids=["realtime", "lockstep"])
def test_sync_lost_stops_on_the_drives_own_timer(rig: Rig) -> None:
    rig.write(eds.CYCLE_PERIOD, 0, 10_000)  # window 10 x 10 ms
    rig.write(eds.INTERPOLATION_PERIOD, 1, 10)  # dt 10 ms
    rig.walk()
    for _ in range(10):
        rig.step(0x0F, 2000)  # 20 N for 0.1 s: the axis moves
    v = rig.node.drive.s.v
    assert v > 0.1
    time.sleep(0.3)  # no SYNC
    rig.wait_for(lambda: rig.state() is State.FAULT, "FAULT", 10.0)
    _fault_seen(rig, cia402.ERR_SYNC_LOST, via_sync=False)
    d = rig.node.drive
    assert d.free_ticks >= 2 and abs(d.s.v) * 1e7 <= 1000  # braked to standstill
    free = [r for r in rig.node.rows if r[COL["sync_counter"]] == -1]
    assert len(free) == d.free_ticks and all(r[COL["late"]] for r in free)
    assert free[0][COL["u_applied"]] < 0  # braking against +v
    torque = [r[COL["u_applied"]] for r in free]
    assert min(torque) >= -1.0 - 1e-12  # m * 0x6085 / 0x2000 = 1 N
    rig.sync()  # SYNC again: the cause is gone
    _fault_reset(rig)


def test_heartbeat_of_the_master_lost(rig: Rig) -> None:
    rig.write(eds.HEARTBEAT_CONSUMER, 1, MASTER << 16 | 400)
    rig.walk()
    rig.send(cob.heartbeat_id(MASTER), b"\x05")  # monitoring starts here
    rig.step(0x0F, 100)
    time.sleep(0.6)
    _fault_seen(rig, cia402.ERR_HEARTBEAT)
    rig.step(0x00)
    rig.step(0x80)
    assert rig.state() is State.FAULT  # the master is still silent: reset refused
    rig.send(cob.heartbeat_id(MASTER), b"\x05")
    _fault_reset(rig)


def test_nmt_pre_operational_while_enabled(rig: Rig) -> None:
    rig.walk()
    for _ in range(5):
        rig.step(0x0F, 1500)
    rig.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
    assert [e.code for e in rig.emcy()] == [cia402.ERR_COMMUNICATION]
    assert rig.state() is State.FAULT_REACTION_ACTIVE
    for _ in range(300):  # SYNC still acts in PRE-OPERATIONAL: the ramp completes
        rig.sync()
        if rig.state() is State.FAULT:
            break
    _fault_seen(rig, cia402.ERR_COMMUNICATION, via_sync=False)
    assert rig.node.drive.session_ended


@pytest.mark.parametrize(("option", "end"), [(0, State.SWITCH_ON_DISABLED),
                                             (2, State.SWITCH_ON_DISABLED),
                                             (6, State.QUICK_STOP_ACTIVE)])
def test_quick_stop_per_option_code(rig: Rig, option: int, end: State) -> None:
    rig.write(eds.QUICK_STOP_OPTION, 0, option)
    rig.write(eds.QUICK_STOP_DECELERATION, 0, 5_000_000)  # 0.5 m/s^2: -0.5 N on a 1 kg mass
    rig.walk()
    for _ in range(30):
        rig.step(0x0F, 1000)
    n = len(rig.node.rows)
    outs = [rig.step(0x02) for _ in range(300)]
    ramp = list(rig.node.rows)[n:]
    states = [_tpdo_state(o) for o in outs]
    if option == 0:
        assert states[0] is State.SWITCH_ON_DISABLED and ramp[0][COL["u_applied"]] == 0.0
        assert [e.state for e in rig.node.drive.states][-2:] == ["QUICK STOP ACTIVE",
                                                                 "SWITCH ON DISABLED"]
        return
    assert states[0] is State.QUICK_STOP_ACTIVE
    assert ramp[0][COL["u_applied"]] == pytest.approx(-0.5) and ramp[0][COL["mode"]] == \
        Mode.SAFE_STOP
    assert states[-1] is end
    if option == 2:
        done = states.index(State.SWITCH_ON_DISABLED)
        assert abs(ramp[done][COL["v"]]) * 1e7 <= 1000 < abs(ramp[done - 1][COL["v"]]) * 1e7
    else:
        assert abs(rig.node.drive.s.v) * 1e7 <= 1000  # stopped, and stays braked
        assert _tpdo_state(rig.step(0x0F)) is State.OPERATION_ENABLED
    assert rig.node.exit_code() == 0  # a quick stop is not a fault


# ------------------------------------------------------------------ determinism, robustness


def _lockstep_run() -> list[tuple]:
    r = Rig()
    try:
        r.walk()
        for k in range(60):
            r.step(0x0F, round(800 * math.sin(k / 7)))
        return list(r.node.rows)
    finally:
        r.close()


def test_lockstep_runs_are_identical_and_equal_the_offline_plant() -> None:
    a, b = _lockstep_run(), _lockstep_run()
    keep = [i for name, i in COL.items() if name not in TIMING]
    assert [[r[i] for i in keep] for r in a] == [[r[i] for i in keep] for r in b]
    plant, dt, s = Plant(), 1e-3, PlantState()
    for k, row in enumerate(a):  # the force over [t_k, t_k+1) is u_applied[k]
        assert (row[COL["t"]], row[COL["x"]], row[COL["v"]], row[COL["z"]]) == \
            (s.t, s.x, s.v, s.z), k
        expected = 0 if k == 0 else round(800 * math.sin((k - 1) / 7))
        assert row[COL["u_applied"]] == expected * NPP
        s = plant.advance(s, row[COL["u_applied"]], dt)
        s = PlantState(s.x, s.v, s.z, s.ua, (k + 1) * dt, s.h)


def test_malformed_frames_are_counted_and_never_crash_the_node(rig: Rig) -> None:
    rig.write(eds.SYNC_OVERFLOW, 0, 5)
    rig.write(eds.HEARTBEAT_CONSUMER, 1, MASTER << 16 | 1000)
    bad = [(cob.NMT_ID, b"\x01"), (cob.NMT_ID, b"\x77\x05"), (cob.SYNC_ID, b"\x01\x02"),
           (cob.SYNC_ID, b"\x00"), (cob.SYNC_ID, b"\x06"), (cob.SYNC_ID, b""),
           (0x605, b"\x40\x41"), (0x605, b"\xe0" + bytes(7)), (cob.heartbeat_id(MASTER), b"")]
    for can_id, data in bad:
        rig.send(can_id, data)
    rig.bus.send(can.Message(arbitration_id=0x605, data=bytes(8), is_extended_id=True))
    rig.bus.send(can.Message(arbitration_id=0x605, is_remote_frame=True,
                             is_extended_id=False))
    rig.send(cob.NMT_ID, cob.nmt_frame(NmtCommand.START, 9))  # another node's
    time.sleep(0.1)  # the abort of the unknown SDO command: not an answer to the next one
    rig.remote.sdo.responses.queue.clear()
    rig.sync(1)
    rig.sync(2)
    rig.sync(4)  # 3 lost
    rig.barrier()
    rx = rig.node.rx.stats
    assert rx.rejected == {"BadNmt": 2, "BadSync": 4, "BadSdo": 2, "BadHeartbeat": 1,
                           "NotClassicCan": 1}
    assert rig.node.rx.ignored == {"remote_frame": 1, "nmt_other_node": 1}
    assert rig.node.sync == {"received": 7, "processed": 3, "counter_gaps": 1, "lost": 1}
    assert rig.sdo(eds.CYCLE_DIAGNOSTICS, 3).raw == 10
    assert rig.node.drive.nmt is cob.NmtState.PRE_OPERATIONAL and rig.thread.is_alive()


def test_the_summary_is_strict_json_and_the_record_streams(rig: Rig, tmp_path: Path) -> None:
    rig.walk()
    for k in range(5):
        rig.step(0x0F, 10 * k)
    rig.node.finish(tmp_path / "drive.json")
    s = read_json(tmp_path / "drive.json")
    assert s["profile"] == "cia402" and s["ticks"] == 6 and s["node_id"] == NID
    assert s["final_state"] == "OPERATION ENABLED" and s["sto"] is None
    assert s["rtt_us"]["n"] == 5 and s["deadline_misses"] == 0
    assert [e["state"] for e in s["states"]][-1] == "OPERATION ENABLED"
    header = (tmp_path / "drive.csv").read_text().splitlines()[0]
    assert header.split(",") == list(RECORD_COLUMNS)
    back = from_jsonable(Cia402Summary, s)  # the harness reads it back typed
    assert back.sync == SyncStats(8, 8, 0, 0) and back.emcy == []
    assert isinstance(back.states[0], StateEvent) and back.rtt_us.n == 5
    assert from_jsonable(DriveSummary, s).ticks == 6  # and as the friction-hil drive's


@pytest.mark.parametrize("rig", [{"duration": 0.005, "lockstep_timeout": 1.0}],
                         indirect=True)
def test_duration_caps_the_record_and_the_node_ends_a_second_after_the_last_sync(
        rig: Rig) -> None:
    """In lockstep the quiet time that ends a complete record is the lockstep timeout
    (here 1 s; a slow master's shutdown is not a gone master)."""
    rig.walk()
    for _ in range(8):
        rig.step(0x0F, 10)
    assert len(rig.node.rows) == 5 and rig.node.drive.k == 8  # the plant goes on
    assert rig.sdo(eds.CYCLE_DIAGNOSTICS, 1).raw == 9  # and the protocol
    rig.thread.join(5.0)
    assert not rig.thread.is_alive()
    assert rig.node.end_reason == "record complete and no SYNC for 1 s"
    assert rig.node.summary().ticks_planned == 5


# ------------------------------------------------------------------ the command line


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "plant_emulator", *args],
                          capture_output=True, text=True, timeout=timeout, check=False)


@pytest.mark.parametrize(("args", "why"), [
    (["--drive", "cia402", "--interface", "virtual"], "needs --node-id"),
    (["--drive", "cia402", "--node-id", "5", "--rate", "100"], "--rate does not apply"),
    (["--drive", "cia402", "--node-id", "200"], "1..127"),
    (["--drive", "cia402", "--node-id", "5", "--eds", "/nonexistent.eds"], "not found"),
    (["--node-id", "5", "--duration", "1"], "--node-id does not apply to --drive "
                                            "friction-hil"),
    (["--interface", "virtual"], "required: --duration"),
])
def test_options_of_the_other_profile_are_clear_errors(args: list[str], why: str) -> None:
    res = _cli(*args)
    assert res.returncode == 2 and why in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def test_an_idle_drive_exits_with_its_summary(tmp_path: Path) -> None:
    res = _cli("--drive", "cia402", "--node-id", "5", "--interface", "virtual", "--channel",
               "idle", "--idle-exit", "0.5", "--summary", str(tmp_path / "s.json"))
    assert res.returncode == 1, res.stderr  # never enabled by a master
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["end_reason"] == "no frame for 0.5 s" and s["ticks"] == 0
    assert s["tx"]["BOOTUP"] == 1


# ------------------------------------------------------------------ receive errors

from tests.udp_datagram import dlc10_datagram, send_datagram, udp_settings  # noqa: E402


def test_a_malformed_datagram_is_counted_and_the_drive_serves_on() -> None:
    """A "frame" of DLC 10 on the udp bus (python-can raises out of recv; before the fix
    the node died of it with a traceback): one rejected RecvError, and the drive still
    answers an SDO read after it. (The test's raw client sees the datagram too.)"""
    settings = udp_settings()
    dbus, bus = can.Bus(**settings), can.Bus(**settings)  # type: ignore[arg-type]
    node = StoppableNode(dbus, Cia402Config(NID, mode="lockstep", session_exit=False,
                                            idle_exit=10.0))
    thread = threading.Thread(target=node.run, kwargs={"gc_pause": False}, daemon=True)
    thread.start()

    def answer(can_id: int, timeout: float = 5.0) -> can.Message:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                msg = bus.recv(0.1)
            except can.CanOperationError:
                continue  # the datagram, as this client receives it
            if msg is not None and msg.arbitration_id == can_id:
                return msg
        raise AssertionError(f"no frame 0x{can_id:03X}")

    try:
        answer(cob.heartbeat_id(NID))  # the boot-up
        send_datagram(settings, dlc10_datagram())
        bus.send(can.Message(arbitration_id=cob.SDO_RX_BASE + NID, is_extended_id=False,
                             data=bytes((0x40, 0x00, 0x10, 0, 0, 0, 0, 0))))  # read 0x1000
        reply = answer(cob.SDO_TX_BASE + NID)
        assert reply.data[0] == 0x43 and int.from_bytes(reply.data[4:8], "little") & \
            0xFFFF == 402
        assert node.rx.stats.rejected == {"RecvError": 1}
    finally:
        node.stop_requested = True
        thread.join(10)
        bus.shutdown()
        dbus.shutdown()
    assert node.end_reason == "stop requested" and node.exit_code() == 0


def test_a_bus_that_keeps_failing_ends_the_drive_faulted(rig: Rig) -> None:
    """recv raising on every call (the bus shut down under the node): the node ends with
    an end reason naming the error, exit 1, no traceback."""
    rig.walk()
    rig.dbus.shutdown()
    rig.thread.join(10)
    assert not rig.thread.is_alive()
    assert rig.node.end_reason.startswith("the bus failed"), rig.node.end_reason
    assert "Cannot operate on a closed bus" in rig.node.end_reason
    assert rig.node.exit_code() == 1


@pytest.mark.parametrize(("index", "sub", "value"), [
    (eds.MAX_TORQUE, 0, 32767), (eds.HEARTBEAT_CONSUMER, 1, 0),
    (eds.FAULT_REACTION_OPTION, 0, 0), (eds.SYNC_OVERFLOW, 0, 100)])
def test_supervision_objects_are_locked_in_operation_enabled(
        rig: Rig, index: int, sub: int, value: int) -> None:
    """A third party's SDO write of the torque limit, the master-heartbeat
    watchdog, the fault reaction or the SYNC overflow in OPERATION ENABLED was accepted;
    now SDO abort 0x08000022 (device state), the value unchanged; accepted again once the
    drive is no longer enabled."""
    rig.walk()
    before = rig.sdo(index, sub).raw
    assert rig.abort_of(index, sub, value) == 0x0800_0022
    assert rig.sdo(index, sub).raw == before
    rig.step(0x07)  # disable operation: SWITCHED ON
    assert rig.abort_of(index, sub, value) is None


# ------------------------------------------------------------------ staying on the bus


def command_line_config(*argv: str) -> Cia402Config:
    """The drive's configuration as ``python -m plant_emulator ARGV`` makes it."""
    from plant_emulator.__main__ import build_parser
    from plant_emulator.drives import emulator_profile

    def usage(message: str) -> NoReturn:
        raise AssertionError(message)

    args = build_parser().parse_args(list(argv))
    return emulator_profile(args.drive).config(args, PlantParams, usage)


def test_by_default_the_drive_stays_on_the_bus_through_nmt_like_a_real_one(
        tmp_path: Path) -> None:
    """Before, the drive left the bus when a master that had enabled it
    said NMT stop or reset node. Now (the command line's default) it stays: STOPPED
    answers heartbeats and obeys NMT start, reset node boots it again with its defaults,
    reset communication too, and a second master session enables it again."""
    cfg = command_line_config("--drive", "cia402", "--node-id", str(NID))
    assert cfg.session_exit is False
    rig = Rig(tmp_path, session_exit=cfg.session_exit)
    hb = cob.heartbeat_id(NID)

    def last_beat() -> bytes:
        return bytes(rig.frames(hb)[-1].data)

    try:
        rig.walk()
        rig.step(0x0F, 100)
        rig.nmt(NmtCommand.STOP)  # the master ends its session
        rig.wait_for(lambda: last_beat() == b"\x04", "heartbeat STOPPED")
        time.sleep(0.25)  # heartbeats go on in STOPPED
        assert rig.thread.is_alive() and last_beat() == b"\x04"
        rig.nmt(NmtCommand.START)
        rig.wait_for(lambda: last_beat() == b"\x05", "heartbeat OPERATIONAL")
        rig.write(eds.MAX_TORQUE, 0, 500)
        boots = len([m for m in rig.frames(hb) if m.data == b"\x00"])
        rig.nmt(NmtCommand.RESET_NODE)
        rig.wait_for(lambda: last_beat() == b"\x7f", "heartbeat PRE-OPERATIONAL")
        assert rig.sdo(eds.MAX_TORQUE).raw != 500  # the defaults again
        assert rig.state() is State.SWITCH_ON_DISABLED  # the fault of the stop is gone
        rig.nmt(NmtCommand.RESET_COMMUNICATION)
        rig.wait_for(lambda: last_beat() == b"\x7f", "heartbeat PRE-OPERATIONAL")
        assert len([m for m in rig.frames(hb) if m.data == b"\x00"]) == boots + 2
        rig.write(eds.MODES, 0, cia402.MODE_CST)  # a second session, as the first
        rig.nmt(NmtCommand.START)
        for cw in (0x06, 0x07):
            rig.step(cw)
        assert state_of(rig.step(0x0F)["TPDO1"][0]) is State.OPERATION_ENABLED
        assert rig.thread.is_alive() and rig.node.end_reason == ""
    finally:
        rig.close()
    assert rig.node.end_reason == "stop requested"


def test_the_harness_option_ends_the_drive_with_the_session() -> None:
    """``--exit-on-session-end`` (what the harness passes, controller.bench.profiles): NMT
    stop after OPERATION ENABLED ends the node."""
    cfg = command_line_config("--drive", "cia402", "--node-id", str(NID),
                              "--exit-on-session-end")
    assert cfg.session_exit is True
    r = Rig(None, session_exit=True)
    r.walk()
    r.step(0x07)  # disable operation first, as the master does
    r.send(cob.NMT_ID, cob.nmt_frame(NmtCommand.STOP, NID))
    r.thread.join(5)
    assert not r.thread.is_alive()
    assert r.node.end_reason == "the master ended the session (NMT)"
    r.close()


def test_disk_full_in_the_drive_names_enospc_and_the_record_reads_back(
        tmp_path: Path) -> None:
    """On the drive: ENOSPC in its record stream; the drive serves on,
    drive.json names ENOSPC and the file, the record reads back, exit code 1."""
    from controller.runtime.records import read_float_columns, read_json
    from tests.disk_full import fill_up

    rig = Rig(tmp_path)
    try:
        assert rig.node.record is not None
        rig.node.record.flush_s = 0.0
        fill_up(rig.node.record, limit=6_000)
        rig.walk()
        for _ in range(60):
            rig.step(0x0F, 10)
        assert rig.thread.is_alive() and rig.node.ticks == 61
    finally:
        rig.close()
    rig.node.finish(tmp_path / "drive.json")
    err = read_json(tmp_path / "drive.json")["record_error"]
    assert err.startswith("ENOSPC") and str(tmp_path / "drive.csv.part") in err, err
    back = read_float_columns(tmp_path / "drive.csv")
    n = len(back["tick"])
    assert 0 < n < 61 and back["tick"] == [float(k) for k in range(n)]
    assert rig.node.exit_code() == 1


# ---------------------------------------------------------------------------------------
# The device's logic without a bus and without the physics: `Cia402Device` driven by
# method calls, on an injected frictionless mass whose motion is exact.


class FreeMass:
    """A frictionless unit mass: the exact motion under a force held over dt, and every
    (force, dt) it was given. The plant the CiA 402 logic is tested on without the
    thesis' friction and its stiff integrator."""

    def __init__(self) -> None:
        self.params = PlantParams()
        self.steps: list[tuple[float, float]] = []

    def advance(self, s: PlantState, force: float, dt: float) -> PlantState:
        self.steps.append((force, dt))
        a = force / self.params.m
        return PlantState(s.x + s.v * dt + a * dt * dt / 2, s.v + a * dt, 0.0, force,
                          s.t + dt, 0.0)

    def friction(self, s: PlantState) -> float:
        return 0.0


class Bare:
    """`Cia402Device` with its frames collected in a list: NMT, SDO, RPDO and SYNC are
    method calls, time is the `now` each call is given."""

    def __init__(self, **cfg: object) -> None:
        self.out: list[tuple[int, bytes]] = []
        self.mass = FreeMass()
        self.d = Cia402Device(Cia402Config(NID, **cfg),  # type: ignore[arg-type]
                              lambda can_id, data: self.out.append((can_id, data)),
                              log=logging.getLogger("drive.bare"), plant=self.mass)
        self.now = 0
        self.rows: list[tuple] = []
        self.d.boot()
        self.d.on_nmt(NmtCommand.START)
        self.d.on_sdo(bytes((0x2F, 0x60, 0x60, 0, cia402.MODE_CST, 0, 0, 0)), 0.0)
        self.rpdo = self.d.rpdos[cob.rpdo_id(1, NID)]

    def step(self, cw: int | None = None, torque: int = 0, data: bytes | None = None
             ) -> tuple[int, int]:
        """RPDO1 (if `cw` or raw `data`), SYNC a period later: (statusword, position)."""
        self.now += round(self.d.dt * 1e9)
        if cw is not None or data is not None:
            ok = self.d.on_rpdo(self.rpdo, data if data is not None else
                                RPDO1.encode(cw, torque), self.now)
            assert ok is (data is None)
        row = self.d.on_sync(self.now, 0, None)
        if row is not None:
            self.rows.append(row)
        tpdo1 = [TPDO1.decode(d) for i, d in self.out if i == cob.tpdo_id(1, NID)]
        return tpdo1[-1]

    def enable(self) -> None:
        for cw in (0x06, 0x07, 0x0F):
            word, _ = self.step(cw)
        assert state_of(word) is State.OPERATION_ENABLED and self.d.k == 0

    def emcy(self) -> list[int]:
        return [cob.Emcy.decode(d).code for i, d in self.out if i == cob.emcy_id(NID)]


def test_the_plant_gets_each_target_one_period_later_and_feedback_is_its_motion() -> None:
    """The walk to OPERATION ENABLED starts the plant clock (nothing integrated before);
    then the target of the RPDO before SYNC k is the force over [t_k, t_k+1), limited to
    0x6072 and quantised to per mille; the position TPDO1 sends is the plant's."""
    b = Bare()
    assert b.mass.steps == []
    b.enable()
    assert b.mass.steps == []  # tick 0: the plant has not moved yet
    lim = b.d.scaling.max_torque_permille
    for torque in (300, -120, 30000):
        b.step(0x0F, torque)
    _, pos = b.step(0x0F, 0)
    npp = b.d.scaling.newton_per_permille
    assert [f for f, _ in b.mass.steps] == [0.0, 300 * npp, -120 * npp, lim * npp]
    assert {dt for _, dt in b.mass.steps} == {b.d.dt} == {1e-3}  # 0x60C2 of the EDS
    assert pos == b.d.scaling.increments(b.d.s.x) and b.d.s.x != 0.0
    assert [r[0] for r in b.rows] == [0, 1, 2, 3, 4]  # a row per tick, from tick 0
    assert b.rows[-1][COL["u_applied"]] == 0.0 and b.emcy() == []


def test_an_rpdo_timeout_brakes_the_mass_to_standstill_then_faults() -> None:
    """0x2002 SYNCs without an RPDO in OPERATION ENABLED: EMCY 0x8250 once, FAULT
    REACTION ACTIVE, the brake opposes the motion within m 0x6085 until |v| is inside the
    standstill window 0x2004 (no friction helps on this mass), then FAULT with no force."""
    b = Bare()
    b.enable()
    for _ in range(20):
        b.step(0x0F, 500)
    v0 = b.d.s.v
    assert v0 > 0
    word = 0
    for _ in range(int(b.d.objects.get(eds.RPDO_TIMEOUT_PERIODS))):
        word, _ = b.step()
    assert state_of(word) is State.FAULT_REACTION_ACTIVE and b.emcy() == [0x8250]
    decel = b.d.objects.get(eds.QUICK_STOP_DECELERATION) / b.d.scaling.increments_per_m
    npp = b.d.scaling.newton_per_permille
    speeds = [b.d.s.v]
    while state_of(word) is State.FAULT_REACTION_ACTIVE and len(speeds) < 2000:
        word, _ = b.step()
        speeds.append(b.d.s.v)
    assert state_of(word) is State.FAULT and b.d.torque == 0 and b.emcy() == [0x8250]
    brakes = [f for f, _ in b.mass.steps[-(len(speeds) - 1):-1]]
    assert all(f < 0 and -f <= b.mass.params.m * decel + npp for f in brakes), brakes
    assert speeds == sorted(speeds, reverse=True)
    assert abs(b.d.s.v) * b.d.scaling.increments_per_m <= b.d.objects.get(
        eds.STANDSTILL_WINDOW)


def test_a_short_rpdo_faults_at_once_and_bit_7_resets_it_once_stopped() -> None:
    """An RPDO1 of 3 bytes: EMCY 0x8210 before the next SYNC, the fault reaction (at
    rest: one period, then FAULT), then controlword 0x00, 0x80 (the rising edge) resets
    it with EMCY 0x0000 and the drive is in SWITCH ON DISABLED, the plant never pushed."""
    b = Bare()
    b.enable()
    b.step(data=b"\x0f\x00\x2c")
    assert b.emcy() == [cia402.ERR_PDO_LENGTH]
    assert b.d.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    word, _ = b.step()
    assert state_of(word) is State.FAULT
    b.step(0x00)
    word, _ = b.step(0x80)
    assert state_of(word) is State.SWITCH_ON_DISABLED and b.emcy() == [0x8210, 0x0000]
    assert {f for f, _ in b.mass.steps} == {0.0}
