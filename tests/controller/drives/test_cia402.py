"""The CiA 402 master (`controller.drives.cia402` under `controller.node`) against the
emulated drive (`plant_emulator.drives.cia402.node`) on python-can's virtual bus, in this process
(the drive's loop in a thread), with a raw python-can client on the same bus as the third
party on a shared bus: a foreign SYNC, a conflicting RPDO, a torque limit lifted by SDO, an
EMCY during the end-of-run shutdown. Each run is 1-2 s."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cia402 import State
from controller.bus.canopen.cob import NmtState
from controller.bus.canopen.heartbeat import ConsumerEntry
from controller.drives.base import DriveError
from controller.drives.canopen_setup import Cia402Settings
from controller.drives.cia402 import Cia402Master, Cia402MasterSummary, EmcySeen
from controller.fixed.registry import ControlSpec
from controller.node import ControllerNode, ControllerSummary, Limits, NodeConfig
from controller.runtime.records import from_jsonable, read_json
from plant_emulator.drives.cia402.device import Cia402Config
from plant_emulator.drives.cia402.node import Cia402Node

NID = 5


class LateEcho:
    """The master's bus, echoing its own frames as udp does, with the echo of each SYNC
    held back until the master has sent the next one: what a vCPU stalled between the
    datagram's deliveries to the drive's socket and the master's did once in CI."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.held: list[can.Message] = []
        self.ready: list[can.Message] = []
        self.late = 0  # echoes that came after the next SYNC was sent

    def __getattr__(self, name: str) -> object:
        return getattr(self.bus, name)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        if msg.arbitration_id == cob.SYNC_ID:
            self.late += len(self.held)
            self.ready += self.held
            self.held = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.ready:
            return self.ready.pop(0)
        end = time.monotonic() + (timeout if timeout is not None else 1e9)
        while True:
            msg = self.bus.recv(max(0.0, end - time.monotonic()))
            if msg is None or msg.arbitration_id != cob.SYNC_ID or msg.is_rx:
                return msg
            self.held.append(msg)  # our own SYNC: it comes back after the next one


class Bench:
    """Master and drive on one virtual channel, and a probe (the third party)."""

    def __init__(self, lockstep: bool = True, rate_hz: float = 100.0, ticks: int = 150,
                 late_echo: bool = False, **settings: object) -> None:
        channel = f"master-{uuid.uuid4().hex}"
        self.dbus = can.Bus(interface="virtual", channel=channel)
        self.mbus = can.Bus(interface="virtual", channel=channel,  # it counts its SYNCs
                            receive_own_messages=not lockstep or late_echo)
        if late_echo:
            self.mbus = LateEcho(self.mbus)  # type: ignore[assignment]
        self.probe = can.Bus(interface="virtual", channel=channel)
        self.drive = Cia402Node(self.dbus, Cia402Config(  # ends with the session
            NID, mode="lockstep" if lockstep else "realtime", idle_exit=10.0,
            session_exit=True))
        self.drive_thread = threading.Thread(target=self.drive.run,
                                             kwargs={"gc_pause": False}, daemon=True)
        s = Cia402Settings(NID, lockstep=lockstep, **settings)  # type: ignore[arg-type]
        od = s.object_dictionary()
        limits = Limits(100.0)
        scaling = s.axis_scaling(od, limits.force)
        spec = ControlSpec("ramp", "pid", rate_hz)
        self.master = Cia402Master(self.mbus, s, round(1e9 / rate_hz), scaling, od)
        self.node = ControllerNode(self.mbus, NodeConfig(
            spec, ticks, stale_cycles=50, limits=limits, idle_exit=10.0,
            wall_clock_ticks=not lockstep), self.master)
        self.ticks: list[int] = []
        orig = self.node._on_sample

        def on_sample(sample, *rest, orig=orig):  # type: ignore[no-untyped-def]
            self.ticks.append(sample.tick)
            orig(sample, *rest)

        self.node._on_sample = on_sample  # type: ignore[method-assign]

    def at_tick(self, tick: int, action: Callable[[], None]) -> None:
        """Run `action` once the controller has reached `tick`: in lockstep just before
        the SYNC that follows its command of `tick` (whatever the machine's speed), in
        real time from another thread that watches the tick."""
        if self.master.s.lockstep:
            _before_sync_at(self, tick, action)
            return

        def wait() -> None:
            end = time.monotonic() + 20
            while (self.node.tick is None or self.node.tick < tick) and \
                    time.monotonic() < end and not self.node.done:
                time.sleep(0.0005)
            action()

        threading.Thread(target=wait, daemon=True).start()

    def send(self, can_id: int, data: bytes) -> None:
        self.probe.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def start_drive(self) -> None:
        if self.drive_thread.ident is None:
            self.drive_thread.start()

    def run(self) -> None:
        self.start_drive()
        try:
            self.node.run()
        except BaseException:
            self.drive.stop_requested = True  # the master never ended the session
            raise
        finally:
            self.drive_thread.join(15)
            assert not self.drive_thread.is_alive(), "the drive did not end"
            for bus in (self.mbus, self.dbus, self.probe):
                bus.shutdown()

    def reasons(self) -> list[str]:
        return [f"{e.fault}: {e.reason}" for e in self.node.fault_events]

    def assert_tick_never_jumped(self) -> None:
        """Lockstep: every tick, in order. Real time: a cycle whose TPDOs came late has
        no sample (on a loaded machine), but the tick counts only the master's SYNCs."""
        if self.master.s.lockstep:
            assert self.ticks == list(range(len(self.ticks))), self.ticks
            return
        assert self.ticks == sorted(set(self.ticks)) and self.ticks[0] == 0, self.ticks
        sync = self.master.sync_thread
        assert sync is not None and self.master.syncs <= sync.sent, (self.master.syncs,
                                                                     sync.sent)

    def assert_drive_safe(self) -> None:
        d = self.drive.drive
        assert d.state is not State.OPERATION_ENABLED and d.torque == 0, d.state


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
def test_a_foreign_sync_latches_a_named_fault_and_the_tick_never_jumps(
        lockstep: bool) -> None:
    """The shared-bus probe: one SYNC with counter 7 that the master did not
    send. Before: the tick jumped (by 121 cycles in the probe), exit 0."""
    b = Bench(lockstep=lockstep)
    b.at_tick(40, lambda: b.send(cob.SYNC_ID, cob.sync_data(7)))
    b.run()
    assert b.node.latched.name == "PEER_FAULT", b.reasons()
    assert "a SYNC the master did not send (counter 7" in b.reasons()[0]
    assert b.node.exit_code() == 1 and b.node.tick is not None and b.node.tick < 100
    b.assert_tick_never_jumped()
    b.assert_drive_safe()


def test_lockstep_takes_the_echo_of_its_sync_after_the_next_one() -> None:
    """CI, udp on loopback: the echo of the master's SYNC 197 came after it had sent 198
    (the drive had answered first) and latched "a SYNC the master did not send" at tick
    4033 of a lockstep identification. Own echoes come late but in order: the run
    completes, every tick in order, and a stranger's SYNC still latches."""
    b = Bench(late_echo=True)
    b.run()
    assert not b.node.latched and b.node.exit_code() == 0, b.reasons()
    assert b.mbus.late >= 140  # type: ignore[attr-defined]
    b.assert_tick_never_jumped()
    assert b.ticks == list(range(150))
    b = Bench(late_echo=True)
    b.at_tick(40, lambda: b.send(cob.SYNC_ID, cob.sync_data(7)))
    b.run()
    assert b.node.latched.name == "PEER_FAULT", b.reasons()
    assert "a SYNC the master did not send (counter 7" in b.reasons()[0]
    b.assert_tick_never_jumped()


def test_an_emcy_during_the_end_of_run_shutdown_latches() -> None:
    """The drive's EMCY arriving while the master shuts the session down after its last
    tick (before: logged as ERROR, never latched, exit 0)."""
    b = Bench(ticks=30)
    orig = b.master._shutdown

    def shutdown(why: str) -> None:
        b.send(cob.emcy_id(NID), cob.Emcy(cia402.ERR_HEARTBEAT, 0x11, bytes(5)).encode())
        orig(why)

    b.master._shutdown = shutdown  # type: ignore[method-assign]
    b.run()
    assert b.node.tick == 29
    assert b.node.latched.name == "PEER_FAULT" and "EMCY 0x8130" in b.reasons()[0]
    assert b.node.exit_code() == 1


def _before_sync_at(b: Bench, tick: int, action: Callable[[], None]) -> None:
    """Run `action` just before the master's lockstep SYNC that follows its command of
    `tick` (so a frame the probe sends lands between that command and the SYNC)."""
    orig = b.master._send_sync
    done: list[bool] = []

    def send_sync() -> None:
        if b.node.tick == tick and not done:
            done.append(True)
            action()
        orig()

    b.master._send_sync = send_sync  # type: ignore[method-assign]


@pytest.mark.parametrize(("permille", "named"), [
    (30000, "internal limit active"),  # beyond 0x6072: the drive clamps and says so
    (-5000, "the drive applies -50.00 N"),  # inside 0x6072: only torque actual shows it
])
def test_a_conflicting_rpdo_latches_from_what_the_drive_applies(
        permille: int, named: str) -> None:
    """A third party's RPDO1 (controlword 0x0F) between the master's
    command and the SYNC. Before: nothing checked the torque the drive applied (the
    master latched only on LIMIT_VELOCITY, 2 ticks later, or never)."""
    b = Bench()
    _before_sync_at(b, 40, lambda: b.send(cob.rpdo_id(1, NID),
                                          b.master.cfg.rpdo.encode(0x0F, permille)))
    b.run()
    assert b.node.latched.name == "PEER_FAULT", b.reasons()
    assert named in b.reasons()[0], b.reasons()
    assert b.node.fault_events[0].tick in (40, 41)  # within the cycle it happened in
    assert b.node.exit_code() == 1
    b.assert_tick_never_jumped()
    b.assert_drive_safe()


def test_the_torque_limit_cannot_be_lifted_mid_run() -> None:
    """The probe's SDO write of 0x6072 = 32767 in OPERATION ENABLED: refused with SDO
    abort 0x08000022 (the drive locks what the master configured); 0x6072 reads back the
    master's value; the run completes unfaulted."""
    b = Bench(ticks=60)
    answers: list[bytes] = []

    def write_limit() -> None:
        b.send(cob.SDO_RX_BASE + NID, bytes((0x2B, 0x72, 0x60, 0, 0xFF, 0x7F, 0, 0)))

    b.at_tick(30, write_limit)
    orig = b.master.on_frame

    def on_frame(msg, rx_ns, orig=orig):  # type: ignore[no-untyped-def]
        if msg.arbitration_id == cob.SDO_TX_BASE + NID:
            answers.append(bytes(msg.data))
        return orig(msg, rx_ns)

    b.master.on_frame = on_frame  # type: ignore[method-assign]
    b.run()
    assert answers and answers[0][0] == 0x80, answers
    assert int.from_bytes(answers[0][4:8], "little") == 0x0800_0022
    assert b.drive.drive.scaling.max_torque_permille == b.master.scaling.max_torque_permille
    assert b.drive.drive.objects.get(eds.MAX_TORQUE) == b.master.scaling.max_torque_permille
    assert not b.node.latched and b.node.exit_code() == 0


def _hog_the_interpreter(seconds: float) -> None:
    """Stall every other thread of this process for `seconds` (the GIL held: what a
    SIGSTOP of the process does to its SYNC thread), then let them run again."""
    import sys

    interval = sys.getswitchinterval()
    sys.setswitchinterval(10 * seconds)
    try:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


def test_the_sync_thread_never_releases_a_burst_after_a_stall() -> None:
    """The SYNC source stalled for 0.5 s at 100 Hz. python-can's
    thread-timed send_periodic then sends every SYNC it missed at once (about 50 within a
    millisecond); `SyncThread` skips them: no two SYNCs closer than half a period, the
    counter without a gap, the stall recorded."""
    from controller.drives.cia402 import SyncThread

    channel = f"sync-{uuid.uuid4().hex}"
    bus, probe = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    dt = 0.01
    sync = SyncThread(bus, dt, 240, tolerated_s=0.1).start()
    try:
        time.sleep(0.2)
        _hog_the_interpreter(0.5)
        time.sleep(0.2)
    finally:
        sync.stop()
    got = []
    while (m := probe.recv(0.0)) is not None:
        got.append((time.perf_counter(), cob.decode_sync(bytes(m.data))))
    bus.shutdown()
    probe.shutdown()
    counters = [c for _, c in got]
    assert counters == list(range(1, len(counters) + 1)), counters
    # the probe read them afterwards: their send instants are the virtual bus's stamps
    assert 35 <= len(counters) <= 50, len(counters)  # 0.9 s at 100 Hz minus ~50 skipped
    assert sync.skipped >= 40 and sync.stall_s is not None and sync.stall_s >= 0.4


def test_a_stalled_sync_thread_latches_and_the_tick_never_jumps() -> None:
    """The master, in real time at 100 Hz, with its process stalled 0.5 s (more than the
    10 periods the drive's RPDO timeout tolerates): a fault latches (the master's SYNC
    stall, or the drive's SYNC loss it reports), the drive ends safe, the tick never
    jumps: no burst of cycles."""
    b = Bench(lockstep=False, ticks=300)
    b.at_tick(40, lambda: _hog_the_interpreter(0.5))
    b.run()
    assert b.node.latched, b.reasons()
    assert b.master.sync_thread is not None and b.master.sync_thread.stall_s is not None
    assert b.node.exit_code() == 1 and b.node.tick is not None and b.node.tick < 100
    b.assert_tick_never_jumped()
    b.assert_drive_safe()


def test_a_conflicting_rpdo_that_overrides_disable_operation_is_a_fault() -> None:
    """The third party keeps sending RPDO1 "enable operation" before every SYNC, the
    master's shutdown included (the shared-bus probe: it overrode the master's "disable
    operation" and the master sent NMT pre-operational at INFO). The master latches, says
    the drive stayed enabled, and the NMT pre-operational that follows makes the drive
    run its fault reaction (0x8100): it ends with no torque."""
    b = Bench()
    orig = b.master._send_sync

    def send_sync() -> None:
        if b.node.tick is not None and b.node.tick >= 40:
            b.send(cob.rpdo_id(1, NID), b.master.cfg.rpdo.encode(0x0F, 1000))
        orig()

    b.master._send_sync = send_sync  # type: ignore[method-assign]
    b.run()
    assert b.node.latched.name == "PEER_FAULT" and b.node.exit_code() == 1, b.reasons()
    assert "the drive applies 10.00 N" in b.reasons()[0]
    assert b.master.state is State.OPERATION_ENABLED  # what it saw after disable operation
    assert any(e.code == cia402.ERR_COMMUNICATION for e in b.drive.drive.emcy)
    b.assert_drive_safe()


def test_rows_are_not_retained_by_the_master_or_the_drive() -> None:
    """On the CiA 402 profile (before, every record row of both nodes was
    also kept in memory): 1500 lockstep cycles, both nodes keep only their newest
    ROWS_KEPT rows; the counts and the streamed statistics cover all of them."""
    from controller.node import ROWS_KEPT
    from plant_emulator.drives.cia402.node import ROWS_KEPT as DRIVE_ROWS_KEPT

    b = Bench(ticks=1500)
    b.run()
    assert not b.node.fault_events, b.reasons()
    s = b.node.summary()
    assert s.cycles == 1500 and s.turnaround_us is not None and s.turnaround_us.n == 1500
    assert len(b.node.rows) == ROWS_KEPT < 1500 and b.node.rows[-1][0] == 1499
    d = b.drive.summary()
    assert d.ticks >= 1500 and len(b.drive.rows) == DRIVE_ROWS_KEPT < d.ticks
    assert b.drive.rows[-1][0] == d.ticks - 1


def _wait(cond: Callable[[], bool], what: str, seconds: float = 5.0) -> None:
    end = time.monotonic() + seconds
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.002)


def _summary_via_json(b: Bench, tmp: Path) -> Cia402MasterSummary:
    """controller.json as the node writes it, read back: the profile's part."""
    b.node.finish(tmp / "controller.json")
    s = from_jsonable(ControllerSummary, read_json(tmp / "controller.json"))
    assert s.profile == "cia402" and isinstance(s.drive, dict), s.drive
    return from_jsonable(Cia402MasterSummary, s.drive)


def test_set_up_walk_and_the_safe_shutdown_at_the_end_of_the_run(tmp_path: Path) -> None:
    """The master configures the drive by SDO (cycle, SYNC counter, torque limit, the
    0x1016 consumer entry watching the master, CST), walks it SWITCH ON DISABLED ->
    READY TO SWITCH ON -> SWITCHED ON -> OPERATION ENABLED (tick 0 is the first cycle
    there), runs every tick in order, then disables operation (SWITCHED ON, no torque)
    and puts the drive in NMT PRE-OPERATIONAL; controller.json says so."""
    b = Bench(ticks=20)
    b.run()
    assert not b.node.fault_events and b.node.exit_code() == 0, b.reasons()
    assert b.ticks == list(range(20))
    d = b.drive.drive
    o = d.objects
    assert o.get(eds.CYCLE_PERIOD) == 10_000 and o.get(eds.MODES) == cia402.MODE_CST
    assert o.get(eds.SYNC_OVERFLOW) == b.master.cfg.sync_overflow == cob.SYNC_COUNTER_MAX
    assert o.get(eds.MAX_TORQUE) == b.master.scaling.max_torque_permille
    assert ConsumerEntry.parse(o.get(eds.HEARTBEAT_CONSUMER, 1)) == ConsumerEntry(
        b.master.s.master_id, b.master.s.master_heartbeat_window_ms)
    assert (d.hb_node, d.hb_ms) == (127, b.master.s.master_heartbeat_window_ms)
    assert [e.state for e in d.states] == [
        "SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
        "SWITCHED ON"]
    assert [e.state for e in d.nmt_events][-2:] == ["OPERATIONAL", "PRE_OPERATIONAL"]
    assert d.torque == 0 and not d.faulted and b.master.session_over
    assert b.master.tx["NMT"] == 2  # start, then pre-operational
    s = _summary_via_json(b, tmp_path)
    assert s.emcy == [] and s.state == "SWITCHED ON" and s.sync_overflow == 240
    assert s.torque_limit_permille == b.master.scaling.max_torque_permille


def test_a_drive_emcy_mid_run_latches_and_reaches_controller_json(tmp_path: Path) -> None:
    """The drive's own fault (an RPDO1 of 3 bytes from the probe: 0x8210 PDO length):
    its EMCY latches PEER_FAULT naming the code, the drive ends with no torque, and the
    EMCY is in controller.json with the tick it came at."""
    b = Bench()
    b.at_tick(30, lambda: b.send(cob.rpdo_id(1, NID), b"\x0f\x00\x2c"))
    b.run()
    assert b.node.latched.name == "PEER_FAULT" and b.node.exit_code() == 1, b.reasons()
    assert "the drive sent EMCY 0x8210" in b.reasons()[0], b.reasons()
    b.assert_tick_never_jumped()
    b.assert_drive_safe()
    s = _summary_via_json(b, tmp_path)
    assert [e.code for e in s.emcy] == [cia402.ERR_PDO_LENGTH]
    assert s.emcy[0] == EmcySeen(s.emcy[0].tick, 0x8210, cia402.error_text(0x8210))
    assert 30 <= s.emcy[0].tick <= 32


def test_the_drives_heartbeat_lost_latches_and_the_drive_is_left_safe() -> None:
    """Real time at 100 Hz: the drive's heartbeat producer stops at tick 20 (its loop
    still answers every SYNC): after the 350 ms window the master latches PEER_FAULT,
    disables operation and ends the session."""
    b = Bench(lockstep=False, ticks=300)
    b.at_tick(20, lambda: b.drive.drive.node.nmt.stop_heartbeat())
    b.run()
    assert b.node.latched.name == "PEER_FAULT" and b.node.exit_code() == 1, b.reasons()
    assert "no heartbeat from the drive" in b.reasons()[0], b.reasons()
    assert b.node.fault_events[0].tick >= 20 + 30  # not before the window
    b.assert_tick_never_jumped()
    b.assert_drive_safe()
    assert b.drive.drive.nmt is NmtState.PRE_OPERATIONAL


def _fault_before_the_master(b: Bench) -> None:
    """The drive in FAULT before the master starts: a third node (0x10) made the drive
    watch its heartbeat (0x1016 by SDO), sent one and went silent (0x8130)."""
    b.start_drive()
    _wait(lambda: b.drive.drive.nmt is NmtState.PRE_OPERATIONAL, "the drive's boot-up")
    entry = ConsumerEntry(0x10, 100).encode()
    b.send(cob.SDO_RX_BASE + NID, bytes((0x23, 0x16, 0x10, 1)) + entry.to_bytes(4, "little"))
    _wait(lambda: b.drive.drive.hb_node == 0x10, "the SDO write of 0x1016")
    b.send(cob.heartbeat_id(0x10), cob.heartbeat_data(NmtState.OPERATIONAL))
    _wait(lambda: b.drive.drive.state is State.FAULT, "FAULT (heartbeat of node 0x10)")


def test_a_drive_found_in_fault_refuses_the_run_with_the_cause() -> None:
    b = Bench()
    _fault_before_the_master(b)
    with pytest.raises(DriveError, match=r"in FAULT .*0x8130.*--fault-reset"):
        b.run()
    assert b.node.cycles == 0 and b.drive.drive.state is State.FAULT


def test_with_fault_reset_the_walk_resets_the_drive_and_the_run_completes() -> None:
    """The same drive with ``fault_reset``: the walk sends the rising edge of bit 7 until
    the drive accepts it (once the master's heartbeat, which it now watches, came), then
    enables it; every tick runs and the run ends unfaulted."""
    b = Bench(ticks=20, fault_reset=True)
    _fault_before_the_master(b)
    b.run()
    assert not b.node.fault_events and b.node.exit_code() == 0, b.reasons()
    assert b.ticks == list(range(20))
    states = [e.state for e in b.drive.drive.states]
    assert states[states.index("FAULT"):][:2] == ["FAULT", "SWITCH ON DISABLED"], states
    assert [e.code for e in b.drive.drive.emcy] == [cia402.ERR_HEARTBEAT, 0x0000]


def test_a_drive_leaving_operation_enabled_without_an_emcy_latches() -> None:
    """A third party's RPDO1 "quick stop" (controlword 0x02) between the master's command
    and the SYNC: the drive enters QUICK STOP ACTIVE (no EMCY: no fault of its own); the
    statusword alone latches PEER_FAULT, named."""
    b = Bench()
    _before_sync_at(b, 40, lambda: b.send(cob.rpdo_id(1, NID),
                                          b.master.cfg.rpdo.encode(0x02, 0)))
    b.run()
    assert b.node.latched.name == "PEER_FAULT" and b.node.exit_code() == 1, b.reasons()
    assert "left OPERATION ENABLED" in b.reasons()[0] and "QUICK STOP ACTIVE" in \
        b.reasons()[0], b.reasons()
    assert b.node.fault_events[0].tick in (40, 41) and b.master.emcy == []
    b.assert_tick_never_jumped()
    b.assert_drive_safe()
