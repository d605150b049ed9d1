"""The emulated CiA 402 drive (`device.Cia402Device`) on a bus: its receive loop, timers, record,
summary and exit code (``python -m plant_emulator --drive cia402``).

One loop reads the bus (``bus.recv``, no notifier thread) and dispatches by COB-ID:
SYNC and RPDOs on the fast path (precompiled codecs), SDO requests to canopen's SdoServer,
NMT and the master's heartbeat to the drive. Between frames it runs the drive's timers
(SYNC loss, heartbeat loss, the own timer of a stop without SYNC). Malformed frames of any
kind are counted by reason and logged (`RxStats`), never acted upon; frames of other nodes
and frames the NMT state does not allow are counted as ignored.

The record (`device.RECORD_COLUMNS`) has one row per plant tick, streamed to disk
during the run; ``--duration`` caps it at round(duration / dt) ticks (the drive keeps
serving the protocol). In real time lateness_ns is the SYNC's receive instant against the
first SYNC's + k dt (0 in lockstep).

The node ends, with `session_exit` (the harness's ``--exit-on-session-end``), when the
master ends the session (NMT enter pre-operational / stop / reset after the drive has been
in OPERATION ENABLED; a stop ramp still braking finishes first); always when the record
is complete and no SYNC came for 1 s, after `idle_exit` s without any frame, when receive
errors have lasted BUS_FAIL_S (the bus is gone: exit 1), or on SIGTERM / SIGINT. Exit
code 1 if any fault reaction ran (or the drive idled out without ever being enabled),
else 0.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, NoReturn

import can

from controller.bus.canopen import cob, eds
from controller.bus.canopen.cob import CobError, NmtState
from controller.bus.canopen.sync import SyncCounter
from controller.bus.classic import NotClassic, not_classic
from controller.bus.own.frames import Mode
from controller.bus.rejects import RejectLog, recv_error_text
from controller.runtime.process import Stop, cpu_times
from controller.runtime.records import RecordStream, write_json
from controller.runtime.timing import ClockMap, LatencyAccumulator, gc_paused, now_ns
from plant_emulator.drives.cia402.device import (
    RECORD_COLUMNS,
    AxisPlant,
    Cia402Config,
    Cia402Device,
    StateEvent,
)
from plant_emulator.drives.cia402.objects import PdoChannel
from plant_emulator.drives.cia402.slave import EmcyEvent, NmtEvent
from plant_emulator.drives.own import DriveSummary, StoEvent, record_failed
from plant_emulator.plant.params import PlantParams

log = logging.getLogger("drive")

SDO_COMMANDS = frozenset(range(7))  # client command specifiers 0..6 (CiA 301)
END_QUIET_S = 1.0  # after the record is complete: no SYNC this long ends the node
BUS_FAIL_S = 1.0  # receive errors this long without a frame between: the bus is gone
MAX_WAIT_S = 0.1
#: The newest record rows kept in memory (tests, a post-mortem look); the record on disk
#: has them all and the summary's statistics are streamed, so memory stays flat.
ROWS_KEPT = 1024


@dataclass(frozen=True)
class SyncStats:
    """SYNC frames: received, acted on, counter gaps and the SYNCs missing by them."""

    received: int = 0
    processed: int = 0
    counter_gaps: int = 0
    lost: int = 0


@dataclass(frozen=True)
class Cia402Summary(DriveSummary):
    """drive.json of the CiA 402 profile: `DriveSummary`'s fields, then the profile's own.

    ticks: record rows; deadline_misses / late_ticks: ticks in OPERATION ENABLED without
    a fresh RPDO; commands_in_time: ticks with one; sto: the first fault (tick, reason,
    tick the last applied RPDO answered); rtt_us: RPDO arrival minus the send instant of
    the TPDO it answered; wakeup_lateness_us: SYNC jitter (real time). Then: the EMCYs
    sent (the fault codes and the resets), NMT and CiA 402 states entered with their
    ticks, SYNC counts, frames ignored by reason, SDO requests and aborts, enables
    refused for want of CST, ticks run on the own timer after a SYNC loss."""

    profile: str = "cia402"
    node_id: int = 0
    period_s: float = math.nan
    final_state: str = ""
    final_nmt: str = ""
    end_reason: str = ""
    faults: int = 0
    emcy: list[EmcyEvent] = field(default_factory=list)
    nmt: list[NmtEvent] = field(default_factory=list)
    states: list[StateEvent] = field(default_factory=list)
    sync: SyncStats = field(default_factory=SyncStats)
    rx_ignored: dict[str, int] = field(default_factory=dict)
    sdo_requests: int = 0
    sdo_aborts: int = 0
    enable_refusals: int = 0
    free_run_ticks: int = 0


class RxLog(RejectLog):
    """The receive side's counts (`RxStats`), its rejections (logged, the first 20 of
    each reason, then counted only) and the frames ignored, by reason."""

    def __init__(self, logger: logging.Logger) -> None:
        super().__init__(logger, "drive")
        self.ignored: dict[str, int] = {}

    def ignore(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1


class Cia402Node:
    """The drive on a bus: the receive loop, the record and the summary (`run_node`'s
    NodeLoop). `plant`: the axis (None: the thesis' plant of `cfg.plant`)."""

    def __init__(self, bus: Any, cfg: Cia402Config, od: Any = None,
                 logger: logging.Logger | None = None, heartbeat: bool = True,
                 plant: AxisPlant | None = None) -> None:
        self.bus, self.cfg = bus, cfg
        self.log = logger or log
        self.rx = RxLog(self.log)
        # the heartbeat producer is the bus's periodic send (none for the warm-up)
        self.drive = Cia402Device(cfg, self._send, bus if heartbeat else None, self.log, od,
                                  plant)
        self.clock = ClockMap()
        self.rows: deque[tuple[Any, ...]] = deque(maxlen=ROWS_KEPT)
        self.ticks = 0  # record rows produced
        self.compute = LatencyAccumulator()
        self.lateness = LatencyAccumulator()
        self.rtt = LatencyAccumulator()
        self.fb_tx: dict[int, int] = {}  # tick -> TPDO send instant, the newest 256 ticks
        self.in_time = 0
        self.record: RecordStream | None = None
        self.cap: int | None = None
        self.misses = 0
        self.late_ticks: list[int] = []
        self.sync = {"received": 0, "processed": 0, "counter_gaps": 0, "lost": 0}
        self.sync_counter = SyncCounter()  # the SYNCs taken (0x1019 its overflow value)
        self.sync0: tuple[int, int, float] | None = None  # (instant, tick, dt) anchor
        self.tx_errors = 0
        self.t_start = time.monotonic()
        self.loop_s = 0.0
        self.stopped_early = False
        self.end_reason = ""
        self.last_frame_ns = now_ns()
        self.handlers: dict[int, Any] = {}
        self.own: set[int] = set()
        self.version = -1
        self.recv_failing_since: int | None = None  # first of consecutive recv errors
        self.recv_error = ""

    # ------------------------------------------------------------------ bus

    def _send(self, can_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        except can.CanError as exc:
            self.tx_errors += 1
            if self.tx_errors <= 20:
                self.log.warning("drive: cannot send 0x%03X: %s", can_id, exc)

    def _rebuild(self) -> None:
        """The dispatch table of the current configuration (COB-IDs may change by SDO)."""
        d = self.drive
        h: dict[int, Any] = {cob_id: partial(self._on_rpdo, ch) for cob_id, ch in
                             d.rpdos.items()}
        if d.hb_ms:
            h[cob.heartbeat_id(d.hb_node)] = self._on_heartbeat
        h[d.node.sdo.rx_cobid] = self._on_sdo
        h[d.sync_id] = self._on_sync
        h[cob.NMT_ID] = self._on_nmt
        self.handlers, self.own, self.version = h, d.own_ids(), d.config_version

    def handle(self, msg: can.Message, now: int) -> None:
        """One received frame."""
        self.rx.stats.received += 1
        if msg.arbitration_id not in self.own or msg.is_extended_id:
            self.last_frame_ns = now  # the udp transport's echoes do not keep us busy
        kind = not_classic(msg)
        if kind is NotClassic.ERROR:
            self.rx.reject("ErrorFrame", kind.value)
        elif kind is NotClassic.EXTENDED or kind is NotClassic.FD:
            self.rx.reject("NotClassicCan", f"0x{msg.arbitration_id:X}: not a classic "
                           "11-bit frame")
        elif kind is NotClassic.REMOTE:
            self.rx.ignore("remote_frame")
        else:
            handler = self.handlers.get(msg.arbitration_id)
            if handler is not None:
                handler(msg, now)
            elif msg.arbitration_id in self.own:
                self.rx.stats.ignored_own += 1
            else:
                self.rx.ignore("other_node")
        self.drive.rejected = self.rx.stats.rejected_total
        if self.drive.config_version != self.version:
            self._rebuild()

    def _on_nmt(self, msg: can.Message, now: int) -> None:
        try:
            command, node = cob.decode_nmt(bytes(msg.data))
        except CobError as exc:
            self.rx.reject("BadNmt", str(exc))
            return
        if node not in (0, self.cfg.node_id):
            self.rx.ignore("nmt_other_node")
            return
        self.rx.stats.accepted += 1
        self.drive.on_nmt(command)

    def _on_sync(self, msg: can.Message, now: int) -> None:
        d = self.drive
        self.sync["received"] += 1
        if d.nmt not in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            self.rx.ignore("sync_in_stopped")
            return
        try:
            counter = cob.decode_sync(bytes(msg.data))
        except CobError as exc:
            self.rx.reject("BadSync", str(exc))
            return
        sc = self.sync_counter
        overflow = sc.overflow = d.objects.get(eds.SYNC_OVERFLOW)
        if overflow:
            if counter is None or counter > overflow:
                self.rx.reject("BadSync", f"SYNC counter {counter} with 0x1019 = {overflow}")
                return
            missing = sc.gap(counter)
            if missing:
                self.sync["counter_gaps"] += 1
                self.sync["lost"] += missing
                self.rx.stats.skips += 1
                self.rx.stats.lost += missing
                if self.sync["counter_gaps"] <= 20:
                    self.log.warning("drive: SYNC counter %d after %d: %d SYNC(s) lost",
                                     counter, sc.last, missing)
            sc.take(counter)
        self.rx.stats.accepted += 1
        self.sync["processed"] += 1
        lateness = 0
        if self.cfg.mode == "realtime" and self.sync0 is not None and d.running:
            t0, k0, dt = self.sync0
            if dt == d.dt:
                lateness = now - (t0 + round((d.k + 1 - k0) * dt * 1e9))
        row = d.on_sync(now, lateness, counter)
        if row is not None:
            if self.sync0 is None or self.sync0[2] != d.dt:
                self.sync0 = (now, row[0], d.dt)
            self._record(row)

    def _on_rpdo(self, ch: PdoChannel, msg: can.Message, now: int) -> None:
        if self.drive.nmt is not NmtState.OPERATIONAL:
            self.rx.ignore("pdo_not_operational")
            return
        arrival = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else now
        if self.drive.on_rpdo(ch, bytes(msg.data), arrival):
            self.rx.stats.accepted += 1
        else:
            self.rx.reject("PdoLength", f"{ch.name} of {len(msg.data)} bytes, the mapping "
                           f"has {ch.codec.length}")

    def _on_sdo(self, msg: can.Message, now: int) -> None:
        if self.drive.nmt is NmtState.STOPPED:
            self.rx.ignore("sdo_in_stopped")
            return
        data = bytes(msg.data)
        if len(data) != 8:
            self.rx.reject("BadSdo", f"SDO request of {len(data)} bytes (8 expected)")
            return
        if data[0] >> 5 not in SDO_COMMANDS:
            self.rx.reject("BadSdo", f"SDO command specifier {data[0] >> 5} is unknown")
        else:
            self.rx.stats.accepted += 1
        try:
            self.drive.on_sdo(data, msg.timestamp)
        except Exception as exc:  # the SDO server must never take the node down
            self.rx.reject("SdoError", f"SDO request {data.hex()}: {exc!r}")

    def _on_heartbeat(self, msg: can.Message, now: int) -> None:
        try:
            cob.decode_heartbeat(bytes(msg.data))
        except CobError as exc:
            self.rx.reject("BadHeartbeat", str(exc))
            return
        self.rx.stats.accepted += 1
        self.drive.on_heartbeat(now)

    # ------------------------------------------------------------------ the loop

    def _record(self, row: tuple[Any, ...]) -> None:
        d = self.drive
        if self.cap is None and self.cfg.duration is not None:
            self.cap = round(self.cfg.duration / d.dt)
        if self.cap is not None and self.ticks >= self.cap:
            return
        self.rows.append(row)
        self.ticks += 1
        tick, cmd_tick, cmd_rx = row[0], row[7], row[14]
        self.compute.add(row[13])
        self.lateness.add(row[11])
        self.fb_tx[tick] = row[12]
        self.fb_tx.pop(tick - 256, None)
        if cmd_rx >= 0 and cmd_tick in self.fb_tx:
            self.rtt.add(cmd_rx - self.fb_tx[cmd_tick])
        if not row[8]:
            self.in_time += 1
        if row[8] and row[9] == Mode.RUN:  # late in OPERATION ENABLED: a deadline miss
            self.misses += 1
            if len(self.late_ticks) < 1000:
                self.late_ticks.append(row[0])
        if self.record is not None:
            self.record.add(row)
            self.record.pump()

    def _timeout(self, now: int) -> float:
        d = self.drive
        due = [self.last_frame_ns + round(self.cfg.idle_exit * 1e9)]
        deadline = d.next_deadline()
        if deadline is not None:
            due.append(deadline)
        if self._record_complete() and d.last_sync_ns is not None:
            due.append(d.last_sync_ns + round(self._quiet_s() * 1e9))
        return min(MAX_WAIT_S, max(0.0, (min(due) - now) / 1e9))

    def _quiet_s(self) -> float:
        """No SYNC this long after a complete record ends the node (lockstep: the
        lockstep timeout, since a slow master is not a gone one)."""
        return self.cfg.lockstep_timeout if self.cfg.mode == "lockstep" else END_QUIET_S

    def _record_complete(self) -> bool:
        return self.cap is not None and self.ticks >= self.cap

    def _end(self, now: int) -> str:
        d = self.drive
        if self.cfg.session_exit and d.session_ended and not d.ramp_active \
                and not d.free_running:
            return "the master ended the session (NMT)"
        if self._record_complete() and d.last_sync_ns is not None and \
                now - d.last_sync_ns > self._quiet_s() * 1e9:
            return f"record complete and no SYNC for {self._quiet_s():g} s"
        if self.recv_failing_since is not None and not d.ramp_active and \
                not d.free_running and now - self.recv_failing_since > BUS_FAIL_S * 1e9:
            return f"the bus failed: receive errors for {BUS_FAIL_S:g} s, last: " \
                   f"{self.recv_error}"
        if now - self.last_frame_ns > self.cfg.idle_exit * 1e9:
            return f"no frame for {self.cfg.idle_exit:g} s"
        return ""

    def boot(self) -> None:
        self.drive.boot()
        self._rebuild()

    def step(self, timeout: float) -> str:
        """Receive (up to `timeout` s), handle, run the timers; the end reason or ""."""
        try:
            msg = self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:  # counted, one line: never a traceback
            msg = None
            self.recv_error = recv_error_text(exc)
            self.rx.reject("RecvError", f"bus receive failed: {self.recv_error}")
            if self.recv_failing_since is None:
                self.recv_failing_since = now_ns()
            else:
                time.sleep(min(timeout, 0.001))  # a persistent error: do not spin
        else:
            self.recv_failing_since = None
        now = now_ns()
        if msg is not None:
            self.handle(msg, now)
        row = self.drive.poll(now)
        if row is not None:
            self._record(row)
        if self.drive.config_version != self.version:
            self._rebuild()
        return self._end(now)

    def run(self, gc_pause: bool = True) -> None:
        """Boot, then serve the bus until an end condition (see the module docstring)."""
        if not gc_pause:
            self._run()
            return
        with gc_paused():
            self._run()

    def _run(self) -> None:
        t0 = time.monotonic()
        try:
            self.boot()
            self.last_frame_ns = now_ns()
            while True:
                reason = self.step(self._timeout(now_ns()))
                if reason:
                    self.end_reason = reason
                    self.log.info("drive: ending: %s", reason)
                    break
        except Stop:
            self.stopped_early = True
            self.end_reason = "stopped by signal"
            self.log.warning("drive: stopped by signal after %d ticks", self.ticks)
        finally:
            self.loop_s = time.monotonic() - t0
            self.drive.node.nmt.stop_heartbeat()

    def warm_up(self) -> None:
        """Every per-SYNC path once off the bus (a scratch node whose frames go nowhere):
        NMT, SDO, RPDO, SYNC through enable, torque, quick stop, a fault and its reset."""
        quiet = logging.getLogger("drive.warmup")
        quiet.disabled = True
        scratch = Cia402Node(_NullBus(), self.cfg, self.drive.objects.od, quiet, False)
        scratch.boot()
        nid = self.cfg.node_id
        rpdo = next(iter(scratch.drive.rpdos.values()), None)

        def feed(can_id: int, data: bytes) -> None:
            scratch.handle(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                       timestamp=time.time()), now_ns())

        feed(cob.NMT_ID, cob.nmt_frame(cob.NmtCommand.START, nid))
        feed(cob.SDO_RX_BASE + nid, bytes((0x2F, 0x60, 0x60, 0, 10, 0, 0, 0)))  # 0x6060 = 10
        feed(cob.SDO_RX_BASE + nid, bytes((0x40, 0x41, 0x60, 0, 0, 0, 0, 0)))  # read 0x6041
        for cw, torque in ((0x06, 0), (0x07, 0), (0x0F, 0), (0x0F, 10), (0x0F, -10),
                           (0x02, 0), (0x02, 0), (0x00, 0)):
            if rpdo is not None and rpdo.codec.length == 4:
                feed(rpdo.cob_id, rpdo.codec.encode(cw, torque))
            feed(scratch.drive.sync_id, b"")
        if rpdo is not None:
            feed(rpdo.cob_id, b"\0")  # a length fault, its reaction, the reset
            for cw in (0x00, 0x00, 0x80):
                feed(rpdo.cob_id, rpdo.codec.encode(cw, 0) if rpdo.codec.length == 4 else b"")
                feed(scratch.drive.sync_id, b"")
        scratch.drive.poll(now_ns())
        scratch.summary()

    def open_record(self, path: Path | None) -> None:
        if path is not None:
            self.record = RecordStream(path, RECORD_COLUMNS, on_error=record_failed)

    # ------------------------------------------------------------------ outputs

    def summary(self) -> Cia402Summary:
        d = self.drive
        user, sys_ = cpu_times()
        sto = StoEvent(*d.first_fault) if d.first_fault is not None else None
        tx = dict(d.tx_counts)
        if self.tx_errors:
            tx["errors"] = self.tx_errors
        return Cia402Summary(
            node="drive", rate_hz=1.0 / d.dt, stopped_early=self.stopped_early,
            final_mode=d.mode.name, rx=self.rx.stats, tx=tx,
            compute_us=self.compute.stats(), cpu_user_s=user, cpu_sys_s=sys_,
            loop_s=self.loop_s, wall_s=time.monotonic() - self.t_start,
            mode=self.cfg.mode, ticks=self.ticks, ticks_planned=self.cap or 0,
            deadline_misses=self.misses, late_ticks=list(self.late_ticks), sto=sto,
            wakeup_lateness_us=self.lateness.stats(), rtt_us=self.rtt.stats(),
            commands_in_time=self.in_time,
            node_id=self.cfg.node_id, period_s=d.dt, final_state=d.state.label,
            final_nmt=d.nmt.name, end_reason=self.end_reason,
            faults=sum(1 for e in d.emcy if e.code), emcy=list(d.emcy),
            nmt=list(d.nmt_events), states=list(d.states), sync=SyncStats(**self.sync),
            rx_ignored=dict(self.rx.ignored), sdo_requests=d.sdo_requests,
            sdo_aborts=d.sdo_aborts, enable_refusals=d.enable_refusals,
            free_run_ticks=d.free_ticks,
            record_error=self.record.error if self.record is not None else None)

    def finish(self, summary: Path | None) -> None:
        """Close the record (complete), write the summary, log the receive statistics."""
        if self.record is not None:
            self.record.close()
        if summary is not None:
            write_json(summary, self.summary())
        s = self.rx.stats
        self.log.info("drive: received %d, accepted %d, rejected %d %s, ignored %s, "
                      "own %d", s.received, s.accepted, s.rejected_total, dict(s.rejected),
                      dict(self.rx.ignored), s.ignored_own)

    def exit_code(self) -> int:
        """1 if a fault reaction ran, or the drive idled out never enabled; else 0."""
        if self.drive.faulted or self.end_reason.startswith("the bus failed") or \
                (self.record is not None and self.record.error):
            return 1
        if self.end_reason.startswith("no frame") and not self.drive.ever_enabled:
            return 1
        return 0


class _NullBus:
    """The warm-up's bus: sends go nowhere, nothing is received."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

    def recv(self, timeout: float | None = None) -> None:
        return None


class Cia402Emulator:
    """`plant_emulator.drives.EmulatorProfile` of a CiA 402 drive."""

    name = "cia402"

    def config(self, args: Any, plant: Callable[[], PlantParams],
               usage: Callable[[str], NoReturn]) -> Cia402Config:
        if args.node_id is None:
            raise ValueError("--drive cia402 needs --node-id (1..127)")
        if args.eds is not None and not args.eds.is_file():
            raise ValueError(f"EDS file {args.eds} not found")
        return Cia402Config(args.node_id, args.eds, plant(), args.mode, args.duration,
                            args.lockstep_timeout, 30.0 if args.idle_exit is None
                            else args.idle_exit, session_exit=bool(args.exit_on_session_end),
                            x0=args.x0)

    def node(self, cfg: Cia402Config) -> Callable[[can.BusABC], Cia402Node]:
        logging.getLogger("canopen").setLevel(logging.WARNING)  # its per-SDO info lines
        od = load_eds(cfg)
        return partial(Cia402Node, cfg=cfg, od=od)


def load_eds(cfg: Cia402Config) -> Any:  # -> canopen.ObjectDictionary
    """The EDS parsed, with the objects the emulated drive needs (ValueError if not)."""
    try:
        od = eds.load_od(cfg.eds, cfg.node_id)
    except Exception as exc:  # canopen raises many kinds on a broken file
        raise ValueError(f"cannot read EDS {cfg.eds or eds.eds_path()}: {exc}") from exc
    needed = (eds.CONTROLWORD, eds.STATUSWORD, eds.TARGET_TORQUE, eds.MODES,
              eds.INTERPOLATION_PERIOD, eds.CYCLE_PERIOD, eds.SYNC_COB_ID, eds.EMCY_COB_ID,
              eds.HEARTBEAT_CONSUMER, eds.HEARTBEAT_PRODUCER, eds.INCREMENTS_PER_M,
              eds.FORCE_PER_TORQUE, eds.RATED_TORQUE, eds.MAX_TORQUE,
              eds.QUICK_STOP_OPTION, eds.FAULT_REACTION_OPTION,
              eds.QUICK_STOP_DECELERATION, eds.RPDO_TIMEOUT_PERIODS, eds.SYNC_LOSS_PERIODS,
              eds.STANDSTILL_WINDOW, eds.SYNC_OVERFLOW, eds.RPDO_COM, eds.TPDO_COM)
    missing = [f"0x{i:04X}" for i in needed if i not in od]
    if missing:
        raise ValueError(f"EDS {cfg.eds or eds.eds_path()} lacks objects the emulated drive "
                         f"needs: {', '.join(missing)}")
    return od


EMULATOR_PROFILE = Cia402Emulator()
