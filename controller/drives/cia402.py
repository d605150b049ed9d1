"""The ``cia402`` drive profile: the controller as CANopen master of a CiA 402 drive in
cyclic synchronous torque (CST, modes of operation 10).

Set-up (`open`) uses the canopen library once (`controller.drives.canopen_setup`): NMT
reset communication and boot-up, identity and CST checks, PDO mapping, cycle period
(0x60C2, 0x1006), heartbeats (0x1016, 0x1017), torque limit 0x6072, mode 10 confirmed on
0x6061. Then the drive goes OPERATIONAL, the master's heartbeat and the SYNC start, and
the state machine is walked to OPERATION ENABLED by the controlword of RPDO1, one step a
cycle, with a timeout and a clear error at each refusal. The first cycle that reports
OPERATION ENABLED is tick 0.

The cycle (no canopen callbacks: frames are read from the bus and decoded by precompiled
codecs, `controller.bus.canopen.pdo`): SYNC(k) -> the drive sends TPDO1 (statusword, position)
and TPDO2 (velocity, torque) sampled at that SYNC -> `Sample(k)` -> the node's force goes
out in RPDO1 (controlword 0x0F, target torque) and the drive applies it at SYNC k+1 (CiA
301 synchronous RPDO: one period of delay). SYNC is periodic, timed by the interface
(python-can's `send_periodic`: on SocketCAN the kernel's broadcast manager sends it, so
no Python thread times the loop; other interfaces use a thread), or in lockstep sent by
the master right after its command. The master counts the SYNCs it sees on the bus (on
SocketCAN its raw socket receives the broadcast manager's frames; elsewhere set
``receive_own_messages = True``), or those it sends in lockstep.

Peer faults (the node latches PEER_FAULT): a statusword other than OPERATION ENABLED
(fault bit included), an EMCY, the drive's heartbeat lost or not OPERATIONAL. On any
latched fault, at exit, SIGTERM or Ctrl-C the master sends zero torque with "disable
operation", waits (a few periods) for SWITCHED ON, and puts the drive in NMT
PRE-OPERATIONAL: the session ends (`session_over`); a new run, with --fault-reset if the
drive faulted, is the re-arm.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from controller.bus.canopen import cia402, cob
from controller.bus.canopen.cia402 import AxisScaling, Command, State
from controller.bus.canopen.pdo import PdoError
from controller.bus.canopen.sync import SyncCounter
from controller.bus.classic import NotClassic, not_classic
from controller.bus.rejects import RejectLog, RxStats, recv_error_text
from controller.drives.base import DriveError, HardLimits, NodeState, Sample, WireRange
from controller.drives.canopen_setup import Cia402Settings, Configured, configure
from controller.runtime.timing import ClockMap, now_ns

log = logging.getLogger("controller")

PROFILE = "cia402"
#: Lockstep on an echoing transport: how many SYNCs back an echo may name (late by up to
#: three cycles). Without echoes (SocketCAN) a stranger's SYNC naming one of these counters
#: goes unnoticed by the master; it never moves the lockstep tick, and the drive, which
#: counts the master's SYNCs, still sees it.
UNECHOED_SYNCS = 4
SHUTDOWN_WAIT_PERIODS = 5  # after "disable operation": cycles to see SWITCHED ON


def wire_of(scaling: AxisScaling) -> WireRange:
    """What CST's objects carry: int32 increments of position and velocity, the drive's
    torque limit 0x6072."""
    top = cia402.INT32_MAX / scaling.increments_per_m
    return WireRange(top, top, scaling.max_force_n,
                     "0x6064 / 0x606C (int32 increments) / 0x6071 up to 0x6072")


class SyncThread:
    """The master's periodic SYNC where the interface has no kernel timer (SocketCAN's
    broadcast manager keeps time by itself): a thread on absolute deadlines t0 + n dt that
    never releases a burst. python-can's thread-timed `send_periodic` catches up on every
    SYNC it missed (after a 2 s SIGSTOP it sent 201 within 20 ms, and the drive ran its
    plant 200 ticks); this one, waking a period or more late, skips the SYNCs it missed
    (the counter goes on with the next one sent, so the drive sees no gap: a real drive
    would have held the torque) and records the stall; one longer than `tolerated_s` is
    reported in `stall_s` (the master latches it)."""

    def __init__(self, bus: can.BusABC, period_s: float, overflow: int,
                 tolerated_s: float) -> None:
        self.bus, self.dt, self.overflow, self.tolerated = bus, period_s, overflow, tolerated_s
        self.sent = 0
        self.skipped = 0
        self.max_late_s = 0.0
        self.stall_s: float | None = None  # the first stall beyond `tolerated_s`
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sync", daemon=True)

    def start(self) -> SyncThread:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(1.0)

    def _run(self) -> None:
        counter, n = SyncCounter(self.overflow), 0
        t0 = time.perf_counter()
        while not self._stop.is_set():
            due = t0 + n * self.dt
            wait = due - time.perf_counter()
            if wait > 0 and self._stop.wait(wait):
                return
            late = time.perf_counter() - due
            self.max_late_s = max(self.max_late_s, late)
            if late >= self.dt:  # woke a period or more late: skip, never catch up
                missed = int(late // self.dt)
                self.skipped += missed
                n += missed
                if late > self.tolerated and self.stall_s is None:
                    self.stall_s = late
            try:
                self.bus.send(can.Message(arbitration_id=cob.SYNC_ID, is_extended_id=False,
                                          data=cob.sync_data(counter.next())))
            except (can.CanError, OSError) as exc:
                self.error = str(exc)
                if self.stall_s is None:
                    log.error("controller: cannot send SYNC: %s", exc)
            else:
                self.sent += 1
            n += 1


def wire_of_objects(scaling: AxisScaling) -> WireRange:
    """What CST's objects can carry at all (before the torque limit is set): int32
    increments of position and velocity, 0x6072 up to 32767 per mille of 0x6076."""
    top = cia402.INT32_MAX / scaling.increments_per_m
    return WireRange(top, top, cia402.INT16_MAX * scaling.newton_per_permille,
                     "0x6064 / 0x606C (int32 increments) / 0x6072 (int16 per mille of the "
                     "rated torque 0x6076)")


@dataclass(frozen=True)
class EmcySeen:
    """An EMCY the master received: the tick (-1 before tick 0), its code and meaning."""

    tick: int
    code: int
    text: str


@dataclass(frozen=True)
class Cia402MasterSummary:
    """The profile's part of controller.json (``drive``): every EMCY seen (the first
    fault's also names the latched fault; the resets 0x0000 only here), the last
    statusword and state, the SYNC counter's overflow value, the SYNCs the SYNC thread
    skipped, the torque limit and its scale."""

    emcy: list[EmcySeen]
    statusword: int | None
    state: str | None
    sync_overflow: int | None
    sync_skipped: int
    torque_limit_permille: int
    newton_per_permille: float


class Cia402Setup:
    """A CiA 402 drive from the node's options: its settings and object dictionary (the
    EDS), the axis units once the force limit is known."""

    def __init__(self, settings: Cia402Settings) -> None:
        self.settings = settings
        self.od = settings.object_dictionary()
        self.wire = wire_of_objects(settings.axis_scaling(self.od, 0.0))
        self.scaling: AxisScaling | None = None

    def check(self, limits: HardLimits) -> None:
        """The drive's torque limit (0x6072) just above the force limit; the limits
        against what CST's objects then carry."""
        self.scaling = self.settings.axis_scaling(self.od, limits.force)
        limits.check(wire_of(self.scaling))

    def drive(self, bus: can.BusABC, period_ns: int, wall_clock_ticks: bool) -> Cia402Master:
        assert self.scaling is not None, "check the limits first"
        return Cia402Master(bus, self.settings, period_ns, self.scaling, self.od)


class Cia402Profile:
    """`controller.drives.base.NodeProfile` of CiA 402 cyclic synchronous torque."""

    name = PROFILE
    c_cycle = False

    def refuse(self, options: Any) -> None:
        """Every option of the other profile applies here too (or is refused by it)."""

    def setup(self, options: Any) -> Cia402Setup:
        return Cia402Setup(settings_of(options))


def settings_of(a: Any) -> Cia402Settings:
    """The master's settings from the node's options (argparse dest names; the axis
    configuration file's [drive] and [safety] merged in); ValueError for bad ones."""
    if a.node_id is None:
        raise ValueError("--drive cia402 needs --node-id N (or [drive] node_id in --config)")
    scaling = None
    given = [a.encoder is not None, a.rated_torque is not None, a.force_per_torque is not None]
    if any(given):
        if not all(given):
            raise ValueError("the axis scaling needs all of [drive] encoder, rated_torque "
                             "and force_per_torque (or none: the EDS's)")
        scaling = AxisScaling(a.encoder, a.rated_torque, a.force_per_torque)

    def ms(seconds: float, name: str) -> int:
        value = round(seconds * 1e3)
        if abs(seconds * 1e3 - value) > 1e-6:
            raise ValueError(f"[safety] {name} = {seconds * 1e3:g} ms: CANopen heartbeats "
                             "are whole milliseconds")
        return value

    return Cia402Settings(
        a.node_id, Path(a.eds) if a.eds else None, a.master_id, scaling,
        ms(a.drive_heartbeat, "drive_heartbeat"),
        ms(a.drive_heartbeat_timeout, "drive_heartbeat_timeout"),
        ms(a.master_heartbeat, "master_heartbeat"),
        ms(a.master_heartbeat_timeout, "master_heartbeat_timeout"),
        a.rpdo_timeout_cycles, fault_reset=bool(a.fault_reset), lockstep=a.lockstep,
        lockstep_timeout_s=a.lockstep_timeout, torque_tolerance_n=a.torque_tolerance)


NODE_PROFILE = Cia402Profile()


@dataclass
class _Cycle:
    """The TPDOs of one SYNC as they arrive."""

    sync: int  # SYNCs counted since the session's first
    statusword: int | None = None
    position: int | None = None
    velocity: int | None = None
    torque: int | None = None
    kernel_ns: int = 0


class Cia402Master:
    """The master of one CiA 402 drive on `bus`."""

    profile = PROFILE
    feedback_name = "TPDO1+2 feedback"
    rearm_hint = ("zero torque and disable operation; the session ends (a new run, with "
                  "--fault-reset, re-arms it)")

    def __init__(self, bus: can.BusABC, settings: Cia402Settings, period_ns: int,
                 scaling: AxisScaling, od: Any = None) -> None:
        self.bus, self.s = bus, settings
        self.period_ns = period_ns
        self.dt = period_ns / 1e9
        self.scaling = scaling
        self.wire = wire_of(scaling)
        self.od = od if od is not None else settings.object_dictionary()
        self.node_id = settings.node_id
        self.emcy_id = cob.emcy_id(self.node_id)
        self.heartbeat_id = cob.heartbeat_id(self.node_id)
        self.own_ids = {cob.rpdo_id(1, self.node_id), cob.heartbeat_id(settings.master_id),
                        cob.NMT_ID, cob.SDO_RX_BASE + self.node_id}
        self.cfg: Configured | None = None
        self.clock = ClockMap()
        self._rejects = RejectLog(log, "controller")
        self._stats = self._rejects.stats
        self._tx = {"RPDO1": 0, "SYNC": 0, "NMT": 0}
        self.sync_task: Any = None
        self.sync_thread: SyncThread | None = None  # kept after the stop (summary)
        self.heartbeat_task: Any = None
        self.network: Any = None
        self.syncs = 0  # SYNCs of the session so far
        self.sync_seen = SyncCounter()  # the SYNCs on the bus (real time)
        self.sync_sent = SyncCounter()  # the SYNCs the master sent (lockstep)
        # lockstep: the counters sent whose echo (udp) has not come back, oldest first
        self._unechoed: deque[int] = deque(maxlen=UNECHOED_SYNCS)
        self.tick0_sync: int | None = None  # the SYNC of tick 0
        self.cycle: _Cycle | None = None
        self.controlword = Command.DISABLE_VOLTAGE.word
        self.state: State | None = None
        self.statusword: int | None = None
        self.peer_fault: str | None = None
        self.last_heartbeat_ns: int | None = None
        self.drive_nmt: cob.NmtState | None = None
        self.emcy: list[EmcySeen] = []
        self.shutdown_pending = False
        self.session_over = False
        self.tick: int | None = None
        #: the torques [per mille] of the last two RPDOs: what the drive may apply now
        self.sent_torque: list[int] = [0, 0]
        self.torque_tol = settings.torque_tolerance_n / scaling.newton_per_permille

    # -------------------------------------------------------------- the protocol seam

    @property
    def stats(self) -> RxStats:
        return self._stats

    @property
    def tx(self) -> dict[str, int]:
        return dict(self._tx)

    def warm_up(self) -> None:
        from controller.bus.canopen import eds

        rpdo, tpdo1, tpdo2 = (eds.codec(self.od, layout) for layout in eds.CST_PDOS)
        tpdo1.decode(tpdo1.encode(0x0237, 0))
        tpdo2.decode(tpdo2.encode(0, 0))
        rpdo.encode(0x0F, self.scaling.torque_permille(0.0))
        cia402.state_of(0x0237)
        cob.decode_sync(cob.sync_data(1))
        self.clock.to_mono_ns(time.time())

    def open(self) -> Sample | None:
        """Configure by SDO, start the cycle, walk to OPERATION ENABLED; the sample of
        tick 0. DriveError if the drive refuses any step."""
        import canopen

        self.network = network = canopen.Network(self.bus)
        node = network.add_node(self.node_id, self.od)
        network.connect()  # the bus is ours: this only starts canopen's notifier thread
        try:
            self.cfg = configure(network, node, self.s, self.dt, self.scaling)
        finally:
            network.notifier.stop(2.0)  # from here the cycle reads the bus itself
            network.notifier = None
        self.statusword = self.cfg.statusword
        self.state = cia402.state_of(self.cfg.statusword)
        # the counter's overflow value is the one configured (0x1019), from here on
        self.sync_seen.overflow = self.sync_sent.overflow = self.cfg.sync_overflow
        self._send_nmt(cob.NmtCommand.START)
        self.start_heartbeat()
        if not self.s.lockstep:
            self._start_sync()
        else:
            self._send_sync()
        return self._walk()

    def on_frame(self, msg: can.Message, rx_ns: int) -> Sample | None:
        self._stats.received += 1
        can_id = msg.arbitration_id
        kind = not_classic(msg)
        if kind is not None:
            self._reject("NotClassicCan", f"0x{can_id:03X}: CAN FD frame" if kind is
                         NotClassic.FD else f"0x{can_id:X}: not a classic data frame")
            return None
        cfg = self.cfg
        data = msg.data
        try:
            if can_id == cob.SYNC_ID:
                if not self.s.lockstep:
                    self._check_sync_thread()
                    self._on_sync(cob.decode_sync(data), msg)
                else:
                    self._on_lockstep_sync(cob.decode_sync(data))
                return None
            if cfg is not None and can_id == cfg.tpdo1_id:
                return self._on_tpdo(1, cfg.tpdo1.decode(data), msg, rx_ns)
            if cfg is not None and can_id == cfg.tpdo2_id:
                return self._on_tpdo(2, cfg.tpdo2.decode(data), msg, rx_ns)
            if can_id == self.emcy_id:
                self._on_emcy(cob.Emcy.decode(data))
                return None
            if can_id == self.heartbeat_id:
                self._on_heartbeat(cob.decode_heartbeat(data), rx_ns)
                return None
        except (cob.CobError, PdoError) as exc:
            self._reject("WrongDlc" if isinstance(exc, PdoError) else "BadFrame", str(exc))
            return None
        if can_id in self.own_ids:
            self._stats.ignored_own += 1
        else:
            self._stats.accepted += 1  # other nodes' traffic (SDO answers, ...): not ours
        return None

    def take_peer_fault(self) -> str | None:
        fault, self.peer_fault = self.peer_fault, None
        return fault

    def command(self, tick: int, force: float) -> None:
        assert self.cfg is not None
        if self.session_over:
            return  # the session ended in this cycle (a fault seen in its feedback)
        word = Command.ENABLE_OPERATION.word if not self.shutdown_pending else \
            cia402.DISABLE_OPERATION.word
        self._send_rpdo(word, self.scaling.torque_permille(force))

    def after_cycle(self, tick: int, node: NodeState, latched_now: bool) -> None:
        if self.shutdown_pending:
            self._shutdown("the controller latched a fault")
        elif self.s.lockstep:
            self._send_sync()

    def next_timer_ns(self, now: int, node: NodeState) -> int | None:
        if self.last_heartbeat_ns is None or self.session_over:
            return None
        if isinstance(self.sync_task, SyncThread):  # its stall flag is read every period
            return min(now + self.period_ns, self.last_heartbeat_ns
                       + self.s.drive_heartbeat_window_ms * 1_000_000)
        return self.last_heartbeat_ns + self.s.drive_heartbeat_window_ms * 1_000_000

    def _check_sync_thread(self) -> None:
        task = self.sync_task
        stall = getattr(task, "stall_s", None)
        if stall is not None and not self.session_over:
            self._peer(f"the master's SYNC thread stalled for {stall * 1e3:.0f} ms (more "
                       f"than the {self.s.rpdo_timeout_periods} periods the drive's RPDO "
                       f"timeout tolerates); {task.skipped} SYNC(s) skipped, none sent as "
                       "a burst")

    def on_timer(self, now: int, node: NodeState) -> None:
        self._check_sync_thread()
        if (self.last_heartbeat_ns is not None and not self.session_over
                and now - self.last_heartbeat_ns > self.s.drive_heartbeat_window_ms * 1e6):
            self._peer(f"no heartbeat from the drive for "
                       f"{(now - self.last_heartbeat_ns) / 1e6:.0f} ms (timeout "
                       f"{self.s.drive_heartbeat_window_ms} ms)")
            self.last_heartbeat_ns = None  # reported once
        if self.shutdown_pending:
            self._shutdown("the controller latched a fault")

    def on_fault(self, node: NodeState, tick: int, immediate: bool) -> None:
        """Any latched fault ends the session: zero torque with "disable operation" now
        (between cycles) or right after this cycle's (zero) command."""
        self.shutdown_pending = True
        if immediate:
            self._shutdown("the controller latched a fault")

    def rearm(self) -> bool:
        return False  # a new run (with --fault-reset) re-arms a CiA 402 session

    def invalid_note(self) -> str:
        rejected = self._stats.rejected
        return f", rejected frames {dict(rejected)}" if rejected else ""

    def summary(self) -> Cia402MasterSummary:
        return Cia402MasterSummary(
            list(self.emcy), self.statusword, self.state.label if self.state else None,
            self.cfg.sync_overflow if self.cfg else None,
            self.sync_thread.skipped if self.sync_thread else 0,
            self.scaling.max_torque_permille, self.scaling.newton_per_permille)

    def close(self, node: NodeState) -> None:
        """Zero torque + disable operation, NMT pre-operational, stop SYNC and heartbeat."""
        try:
            if self.cfg is not None and not self.session_over:
                self._shutdown("the controller is leaving")
        except (can.CanError, OSError) as exc:
            log.error("controller: could not leave the drive safe: %s", exc)
        finally:
            for task in (self.sync_task, self.heartbeat_task):
                if task is not None:
                    try:
                        task.stop()
                    except (can.CanError, OSError) as exc:
                        log.error("controller: could not stop a periodic frame: %s", exc)
            self.sync_task = self.heartbeat_task = None

    # -------------------------------------------------------------- sending

    def _send(self, can_id: int, data: bytes, name: str) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        self._tx[name] += 1

    def _send_rpdo(self, controlword: int, torque: int) -> None:
        assert self.cfg is not None
        self.controlword = controlword
        self.sent_torque = [self.sent_torque[1], torque]
        self._send(self.cfg.rpdo_id, self.cfg.rpdo.encode(controlword, torque), "RPDO1")

    def _send_nmt(self, command: cob.NmtCommand) -> None:
        self._send(cob.NMT_ID, cob.nmt_frame(command, self.node_id), "NMT")

    def _sync_frames(self) -> list[can.Message]:
        overflow = self.cfg.sync_overflow if self.cfg else 0
        counters = range(1, overflow + 1) if overflow else [None]
        return [can.Message(arbitration_id=cob.SYNC_ID, data=cob.sync_data(c),
                            is_extended_id=False) for c in counters]

    def start_heartbeat(self) -> None:
        """The master's heartbeat (OPERATIONAL) every master_heartbeat_ms, timed by the
        interface like the SYNC."""
        self.heartbeat_task = self.bus.send_periodic(
            can.Message(arbitration_id=cob.heartbeat_id(self.s.master_id),
                        data=cob.heartbeat_data(cob.NmtState.OPERATIONAL),
                        is_extended_id=False), self.s.master_heartbeat_ms / 1e3)

    def _start_sync(self) -> None:
        """SocketCAN: the kernel's broadcast manager; elsewhere `SyncThread` (no bursts;
        a stall of more periods than the drive's RPDO timeout is a fault)."""
        if type(self.bus).__name__ == "SocketcanBus":
            self.sync_task = self.bus.send_periodic(self._sync_frames(), self.dt)
        else:
            overflow = self.cfg.sync_overflow if self.cfg else 0
            self.sync_task = self.sync_thread = SyncThread(
                self.bus, self.dt, overflow, self.s.rpdo_timeout_periods * self.dt).start()

    def _send_sync(self) -> None:
        """Lockstep: one SYNC now (with the next counter); a new cycle begins."""
        counter = self.sync_sent.next()
        if counter is not None:
            self._unechoed.append(counter)
        self._send(cob.SYNC_ID, cob.sync_data(counter), "SYNC")
        self._new_cycle(1, now_ns())

    # -------------------------------------------------------------- receiving

    def _reject(self, reason: str, detail: str) -> None:
        self._rejects.reject(reason, detail)

    def _on_sync(self, counter: int | None, msg: can.Message) -> None:
        """A SYNC on the bus: the master's own (its periodic source) starts a cycle. The
        master knows the counter it sends next, so any other counter (a second SYNC
        producer, SYNCs of ours lost) is a named fault and never moves the tick."""
        expected = self.sync_seen.expected()
        if expected is not None and counter != expected:
            self._foreign_sync(counter, expected)
            return
        self._stats.accepted += 1
        self.sync_seen.take(counter)
        kernel = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else now_ns()
        self._new_cycle(1, kernel)

    def _on_lockstep_sync(self, counter: int | None) -> None:
        """Lockstep: the master sends every SYNC itself, so the only SYNC it may see is
        the echo of one it sent (the udp transport echoes). The echo may come after the
        drive's answer to it, even after the next SYNC (udp on loopback delivers one
        datagram to each socket in turn, and a preempted vCPU can stall between two:
        measured in CI, the echo of SYNC 197 after SYNC 198 was sent), but a node's own
        frames come back in order: an echo names a counter still unechoed, and the older
        ones before it never will. Any other counter is a SYNC the master did not send."""
        overflow = self.cfg.sync_overflow if self.cfg else 0
        if not overflow:
            self._stats.ignored_own += 1
            return
        if counter in self._unechoed:
            while self._unechoed.popleft() != counter:
                pass
            self._stats.ignored_own += 1
            return
        self._foreign_sync(counter, None)

    def _foreign_sync(self, counter: int | None, expected: int | None) -> None:
        self._reject("ForeignSync", f"SYNC with counter {counter}"
                     + (f", the master's next is {expected}" if expected is not None else
                        f", the master sent {self.sync_sent.last or 0} last"))
        if not self.session_over:
            self._peer(f"a SYNC the master did not send (counter {counter}"
                       + (f", expected {expected}" if expected is not None else "")
                       + "): a second SYNC producer on the bus, or the master's own SYNCs "
                       "lost; the cycle is no longer the master's")

    def _new_cycle(self, step: int, kernel_ns: int) -> None:
        c = self.cycle
        if c is not None and c.velocity is None and self.tick0_sync is not None:
            self._reject("Incomplete", f"TPDOs of SYNC {c.sync - self.tick0_sync} incomplete "
                         "when the next SYNC came")
        self.syncs += step
        self.cycle = _Cycle(self.syncs, kernel_ns=kernel_ns)

    def _on_tpdo(self, n: int, values: tuple[Any, ...], msg: can.Message, rx_ns: int
                 ) -> Sample | None:
        c = self.cycle
        if c is None:
            self._reject("Unexpected", f"TPDO{n} before any SYNC")
            return None
        if n == 1:
            if c.statusword is not None:
                self._reject("Repeated", f"TPDO1 twice after SYNC {c.sync}")
                return None
            c.statusword, c.position = int(values[0]), int(values[1])
            self._on_statusword(c.statusword)
            return None
        if c.statusword is None or c.velocity is not None:
            self._reject("Unexpected", f"TPDO2 without its TPDO1 after SYNC {c.sync}")
            return None
        self._stats.accepted += 2
        c.velocity, c.torque = int(values[0]), int(values[1])
        if self.tick0_sync is None:
            return None  # still walking (`_walk` reads the cycle)
        assert c.position is not None
        self._check_torque(c.torque)
        tick = c.sync - self.tick0_sync
        self.tick = tick
        kernel = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else rx_ns
        return Sample(tick, self.scaling.metres(c.position), self.scaling.metres(c.velocity),
                      rx_ns, kernel)

    def _check_torque(self, actual: int) -> None:
        """What the drive applies (torque actual 0x6077, sampled at this SYNC) must be the
        master's command (the RPDO before this SYNC, or the one before it if that came
        late) within the axis file's tolerance: else another RPDO, a lifted 0x6072 or a
        drive not following is driving the axis."""
        if self.session_over or self.state is not State.OPERATION_ENABLED:
            return
        if all(abs(actual - sent) > self.torque_tol for sent in self.sent_torque):
            npp = self.scaling.newton_per_permille
            self._peer(f"the drive applies {actual * npp:.2f} N (0x6077 = {actual} per "
                       f"mille), the master commanded {self.sent_torque[1] * npp:.2f} N "
                       f"(tolerance {self.s.torque_tolerance_n:g} N): another RPDO on the "
                       "bus, or the drive's torque limit changed?")

    def _on_statusword(self, word: int) -> None:
        state = cia402.state_of(word)
        if state is not self.state or word != self.statusword:
            log.info("controller: drive statusword 0x%04X (%s)", word,
                     state.label if state else "no state")
        self.state, self.statusword = state, word
        if self.tick0_sync is not None and not self.session_over and \
                state is not State.OPERATION_ENABLED:
            self._peer(f"the drive left OPERATION ENABLED: statusword 0x{word:04X} "
                       f"({state.label if state else 'no state'})")
        elif self.tick0_sync is not None and not self.session_over and \
                word & cia402.Sw.INTERNAL_LIMIT:
            self._peer(f"the drive reports an internal limit active (statusword "
                       f"0x{word:04X}, bit 11): it does not apply the master's command "
                       "(the master never commands beyond 0x6072)")

    def _on_emcy(self, e: cob.Emcy) -> None:
        self._stats.accepted += 1
        text = cia402.error_text(e.code)
        self.emcy.append(EmcySeen(self.tick if self.tick is not None else -1, e.code, text))
        if e.code == 0:
            log.info("controller: drive EMCY 0x0000 (error reset)")
            return
        log.error("controller: drive EMCY 0x%04X (%s), error register 0x%02X", e.code, text,
                  e.register)
        self._peer(f"the drive sent EMCY 0x{e.code:04X} ({text}), error register "
                   f"0x{e.register:02X}")

    def _on_heartbeat(self, state: cob.NmtState, rx_ns: int) -> None:
        self._stats.accepted += 1
        self.last_heartbeat_ns = rx_ns
        if state is not self.drive_nmt:
            log.info("controller: drive NMT state %s", state.name)
        self.drive_nmt = state
        if self.tick0_sync is not None and not self.session_over and \
                state is not cob.NmtState.OPERATIONAL:
            self._peer(f"the drive's heartbeat reports NMT {state.name}")

    def _peer(self, reason: str) -> None:
        if self.peer_fault is None:
            self.peer_fault = reason

    # -------------------------------------------------------------- walk and shutdown

    def _walk(self) -> Sample:
        """Cycle RPDO1 with zero torque, stepping the controlword by the statusword, until
        a complete cycle reports OPERATION ENABLED: its sample is tick 0."""
        last_state, since = self.state, time.monotonic()
        sent_for = -1
        step_s = self.s.window(self.s.step_timeout_s)
        deadline_boot = time.monotonic() + self.s.window(max(1.0, 50 * self.dt))
        while True:
            msg = self._recv(0.05)
            now = time.monotonic()
            if msg is not None:
                self.on_frame(msg, now_ns())
            c = self.cycle
            if self.peer_fault is not None:  # an EMCY while enabling
                if not self.s.fault_reset:
                    raise DriveError(f"while enabling: {self.peer_fault}; find the cause, "
                                     "then run with --fault-reset to reset it")
                self.peer_fault = None  # the walk resets the fault
            if c is None or c.velocity is None:
                if self.syncs == 0 and now > deadline_boot:
                    raise DriveError("no SYNC seen on the bus: the master must receive its "
                                     "own SYNC (SocketCAN does; on other interfaces set "
                                     "receive_own_messages = True in the bus config)")
                if c is not None and c.statusword is None and now - since > step_s:
                    raise DriveError(f"no TPDO from node {self.node_id} for "
                                     f"{step_s:g} s after NMT start")
                continue
            if c.sync == sent_for:
                continue  # answered this cycle already
            state = self.state
            if state is State.OPERATION_ENABLED:
                self.tick0_sync = c.sync
                self.tick = 0
                assert c.position is not None and c.velocity is not None
                log.info("controller: drive in OPERATION ENABLED (CST); tick 0")
                rx = now_ns()
                return Sample(0, self.scaling.metres(c.position),
                              self.scaling.metres(c.velocity), rx, c.kernel_ns or rx)
            if state is not last_state:
                last_state, since = state, now
            elif now - since > step_s:
                raise DriveError(self._refusal(state, c.statusword))
            cmd = cia402.walk_command(state) if state is not None else None
            if state in (State.FAULT, State.FAULT_REACTION_ACTIVE) and not self.s.fault_reset:
                raise DriveError(f"the drive went to {state.label} while enabling "
                                 f"(statusword 0x{c.statusword:04X}); run with --fault-reset "
                                 "to reset it")
            word = cmd.word if cmd is not None else self.controlword
            if cmd is Command.FAULT_RESET and self.controlword & cia402.CW_FAULT_RESET_BIT:
                word = Command.DISABLE_VOLTAGE.word  # bit 7 low first: a rising edge next
            self._send_rpdo(word, 0)
            sent_for = c.sync
            if self.s.lockstep:
                self._send_sync()

    def _refusal(self, state: State | None, word: int | None) -> str:
        cmd = cia402.command_of(self.controlword)
        return (f"the drive stayed in {state.label if state else 'no state'} for "
                f"{self.s.window(self.s.step_timeout_s):g} s after controlword "
                f"0x{self.controlword:04X} "
                f"({cmd.name if cmd else 'no command'}): statusword 0x{word or 0:04X}"
                + (f"; EMCY {self.emcy[-1].code:04X} ({self.emcy[-1].text})" if self.emcy
                   else ""))

    def _shutdown(self, why: str) -> None:
        """Zero torque + disable operation, see SWITCHED ON (a few periods), then NMT
        pre-operational; the session is over."""
        if self.session_over:
            return
        self.session_over = True
        self.shutdown_pending = False
        assert self.cfg is not None
        log.warning("controller: %s: zero torque, disable operation, NMT pre-operational",
                    why)
        self._send_rpdo(cia402.DISABLE_OPERATION.word, 0)
        wait = self.s.window(max(SHUTDOWN_WAIT_PERIODS * self.dt, 0.05))
        if self.s.lockstep:
            # the TPDOs of the SYNC already sent first, then one more SYNC: the drive's
            # answer to it tells its state (however long a slow machine takes for it)
            def answered() -> bool:
                return self.cycle is None or self.cycle.velocity is not None

            self._receive_until(answered, wait)
            self._send_sync()
            self._receive_until(answered, wait)
        else:
            self._receive_until(lambda: self.state is not State.OPERATION_ENABLED, wait)
        log.info("controller: drive statusword 0x%04X (%s) after disable operation",
                 self.statusword or 0, self.state.label if self.state else "no state")
        if self.state is State.OPERATION_ENABLED:
            after = "a cycle" if self.s.lockstep else f"{wait * 1e3:.0f} ms"
            log.error("controller: the drive is still in OPERATION ENABLED %s after "
                      "disable operation (another master's RPDO?)", after)
            self._peer(f"the drive stayed in OPERATION ENABLED {after} after "
                       "disable operation (statusword "
                       f"0x{self.statusword or 0:04X}): another RPDO on the bus?")
        self._send_nmt(cob.NmtCommand.ENTER_PRE_OPERATIONAL)
        if self.sync_task is not None:
            self.sync_task.stop()
            self.sync_task = None

    def _receive_until(self, done: Callable[[], bool], seconds: float) -> None:
        end = time.monotonic() + seconds
        while not done() and time.monotonic() < end:
            msg = self._recv(max(0.0, end - time.monotonic()))
            if msg is not None:
                self.on_frame(msg, now_ns())

    def _recv(self, timeout: float) -> can.Message | None:
        """`bus.recv` outside the node's loop (enabling, the shutdown): a receive error
        is counted and logged in one line (rejected RecvError), as a frame not received."""
        try:
            return self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:
            self._reject("RecvError", f"bus receive failed: {recv_error_text(exc)}")
            time.sleep(min(timeout, 0.001))
            return None



