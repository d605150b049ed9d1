"""The plant emulator as a CAN node: it behaves like a servo drive on the HIL bus.

Per tick k (period dt, absolute schedule t_k = t_0 + k dt):

- FEEDBACK(k) carries the state sampled at t_k (x, v quantised by the codec, saturating).
- The force applied over [t_k, t_k+1) is the newest valid FORCE_CMD received by the
  decision instant (zero-order hold). Real-time mode decides at t_k+1: the command
  answering tick k met its deadline if it arrived (kernel rx timestamp) before t_k+1;
  otherwise the tick is late and the previous command is held. Lockstep mode decides
  when the command for tick k has arrived, so a run is deterministic and equals the
  offline bench with `WireModel.can()` bit for bit.
- `cmd_timeout_cycles` consecutive intervals without a new valid command: safe torque
  off (force 0), DRIVE_STATUS mode SAFE_STOP with Flt_CmdTimeout, latched until re-armed
  with SIGUSR1 (a drive's reset input).
- Every received frame is validated (`controller.bus.own.receiver.Receiver`); rejected frames
  are counted and logged and never applied. Commands answering an older tick than the
  one already applied are rejected as stale (Flt_CmdStale); a command may answer the next
  tick (the controller's final zero force, sent before it exits).
- CTRL_STATUS SAFE_STOP before the last tick (the controller stopped): safe torque off at
  once (Flt_PeerFault), latched like a command timeout.
- DRIVE_STATUS on its phase of the DBC's schedule (`controller.bus.own.schedule`).

The per-tick record (`RECORD_COLUMNS`) is streamed to disk during the run (at least every
second); the JSON summary is written at exit. FEEDBACK's send instant (fb_tx_ns) is taken
just before the frame goes to the bus, so no receiver can see it earlier.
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
from typing import Any, ClassVar, NoReturn

import can

from controller.bus.own import frames, schedule
from controller.bus.own.counters import unwrap_tick
from controller.bus.own.receiver import Receiver
from controller.bus.own.schedule import MAX_LOOP_RATE_HZ
from controller.bus.rejects import recv_error_text
from controller.bus.report import NodeSummary
from controller.runtime.process import Stop, cpu_times
from controller.runtime.records import RecordStream, write_json
from controller.runtime.timing import (
    LOCKSTEP_WINDOW_S,
    ClockMap,
    LatencyAccumulator,
    LatencyStats,
    RunMode,
    Schedule,
    gc_paused,
    now_ns,
    wait_until,
)
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState

log = logging.getLogger("drive")

#: The newest record rows kept in memory (tests, a post-mortem look); the record on disk
#: has them all and the summary's statistics are streamed, so memory stays flat.
ROWS_KEPT = 1024
PENDING_MAX = 4096  # commands waiting for their interval (a drive this far behind drops)

RECORD_COLUMNS = ("tick", "t", "x", "v", "z", "u_applied", "F", "cmd_tick", "late", "mode",
                  "wake_ns", "lateness_ns", "fb_tx_ns", "compute_ns", "cmd_rx_ns")


@dataclass(frozen=True)
class DriveConfig:
    """Everything the drive emulator needs besides its bus."""

    rate_hz: float
    duration: float
    plant: PlantParams = field(default_factory=PlantParams)
    mode: RunMode = "realtime"
    cmd_timeout_cycles: int = 10
    spin_us: float = 200.0  # poll (spin) this long before each deadline
    lockstep_timeout: float = LOCKSTEP_WINDOW_S  # s to wait for a command in lockstep
    start_delay: float = 0.05  # s from start to tick 0 (real time)
    x0: float = 0.0  # m: where the axis stands when the drive starts

    def __post_init__(self) -> None:
        if not math.isfinite(self.x0):
            raise ValueError(f"x0 must be a finite position [m], got {self.x0!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate must be > 0 Hz, got {self.rate_hz!r}")
        if self.rate_hz > MAX_LOOP_RATE_HZ:
            raise ValueError(f"rate {self.rate_hz:g} Hz is above {MAX_LOOP_RATE_HZ:g} Hz, what "
                             "the node loops and the bus can carry (controller.bus.own.schedule)")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a finite number > 0 s, got {self.duration!r}")
        if self.cmd_timeout_cycles < 1:
            raise ValueError("cmd_timeout_cycles must be >= 1")
        if self.mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode must be realtime or lockstep, got {self.mode!r}")
        for name, value, hi in (("spin_us", self.spin_us, 1e6 / self.rate_hz),
                                ("start_delay", self.start_delay, 60.0),
                                ("lockstep_timeout", self.lockstep_timeout, 600.0)):
            if not (math.isfinite(value) and 0 <= value <= hi):
                raise ValueError(f"{name} must be a finite number in [0, {hi:g}], "
                                 f"got {value!r}")
        if self.lockstep_timeout == 0:
            raise ValueError("lockstep_timeout must be > 0")
        if self.n_ticks < 1:
            raise ValueError(f"duration {self.duration!r} s is shorter than one period")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_ticks(self) -> int:
        return round(self.duration * self.rate_hz)


@dataclass(frozen=True)
class Command:
    """A validated FORCE_CMD: answered tick (unwrapped), force, arrival (perf ns)."""

    tick: int
    force: float
    arrival_ns: int


@dataclass(frozen=True)
class StoEvent:
    """The drive's safe torque off: tick, reason, tick of the last command applied."""

    tick: int
    reason: str
    last_cmd_tick: int | None


@dataclass(frozen=True)
class DriveSummary(NodeSummary):
    """drive.json: the drive's counts, deadline misses, latencies and safe stop."""

    mode: str = "realtime"
    ticks: int = 0
    ticks_planned: int = 0
    deadline_misses: int = 0
    late_ticks: list[int] = field(default_factory=list)
    sto: StoEvent | None = None
    wakeup_lateness_us: LatencyStats | None = None
    rtt_us: LatencyStats | None = None
    commands_in_time: int = 0
    record_error: str | None = None  # the record stopped (ENOSPC ...): errno and file
    end_reason: str = ""  # why the run ended before its last tick ("" : it did not)
    commands_dropped: int = 0  # waiting commands dropped, the drive PENDING_MAX behind


class Drive:
    """Drive state machine, independent of the bus: feed it frames, ask it for forces."""

    def __init__(self, cfg: DriveConfig) -> None:
        self.cfg = cfg
        self.rx = Receiver("drive", {frames.FEEDBACK_ID, frames.DRIVE_STATUS_ID}, log)
        self.clock = ClockMap()
        self.k = 0  # newest tick whose FEEDBACK was sent
        #: Valid commands newer than the applied one, in arrival order (so in tick order:
        #: each is newer than the one before); at most PENDING_MAX (a drive that far behind
        #: its schedule drops the oldest, counted in `dropped_commands`).
        self.pending: deque[Command] = deque(maxlen=PENDING_MAX)
        self.dropped_commands = 0
        self.applied: Command | None = None
        self.newest_tick = -1  # newest command tick accepted (for the stale check)
        self.streak = 0  # consecutive intervals without a new command
        self.sto = False
        self.sto_event: StoEvent | None = None  # the newest safe torque off
        self.sto_events: list[StoEvent] = []
        self.mode = frames.Mode.INIT
        self.flags = frames.Fault(0)  # raised since the last DRIVE_STATUS
        self.ctrl_mode: frames.Mode | None = None
        self.controller_stopped = False  # CTRL_STATUS SAFE_STOP seen
        self.rearm_requested = False

    # ---------------------------------------------------------------- receiving

    def on_message(self, msg: can.Message) -> None:
        got = self.rx.receive(msg)
        if got is None:
            return
        frame, _ = got
        if isinstance(frame, frames.ForceCommand):
            self._on_command(frame, msg)
        elif isinstance(frame, frames.Status) and frame.source == "CONTROLLER":
            if frame.mode != self.ctrl_mode:
                log.info("drive: controller reports mode %s faults %s at tick %d",
                         frame.mode.name, frame.faults, frame.tick)
                self.ctrl_mode = frame.mode
            if frame.mode is frames.Mode.SAFE_STOP:
                self.controller_stopped = True

    def _on_command(self, cmd: frames.ForceCommand, msg: can.Message) -> None:
        tick = unwrap_tick(self.k + 1, cmd.tick)  # up to the next tick: a final zero force
        if tick <= self.newest_tick:
            self.rx.reject("Stale", f"FORCE_CMD answers tick {tick}, newest accepted "
                           f"{self.newest_tick}", frames.Fault.CMD_STALE)
            return
        self.newest_tick = tick
        arrival = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else now_ns()
        if len(self.pending) == PENDING_MAX:
            if not self.dropped_commands:
                log.error("drive: %d commands waiting: the drive is that many periods "
                          "behind its schedule; dropping the oldest (counted)", PENDING_MAX)
            self.dropped_commands += 1
        self.pending.append(Command(tick, cmd.force, arrival))

    # ---------------------------------------------------------------- deciding

    def decide(self, k: int, deadline_ns: int | None) -> tuple[float, int, bool]:
        """Force over interval k: (force, tick of the applied command or -1, late).

        Commands that arrived after `deadline_ns` wait for the next interval.
        """
        if self.rearm_requested:
            self.rearm_requested = False
            if self.sto:
                log.warning("drive: re-armed at tick %d (SIGUSR1)", k)
            self.sto, self.streak, self.controller_stopped = False, 0, False
            self.mode = frames.Mode.RUN if self.applied else frames.Mode.INIT
        # The commands answering up to tick k that arrived in time are a prefix of
        # `pending` (tick and arrival order agree): the newest of them applies, the older
        # ones are dropped. O(1) a tick: before, two scans of the whole list, which grew
        # with the drive's lag behind its schedule and so made it later still (a loaded
        # machine: 4 ms a tick and 134 s behind after 4 minutes at 1 kHz, the list
        # growing 100 B a tick).
        pending, chosen = self.pending, None
        while pending and pending[0].tick <= k and (
                deadline_ns is None or pending[0].arrival_ns <= deadline_ns):
            chosen = pending.popleft()
        fresh = chosen is not None
        if chosen is not None:
            self.applied = chosen
            self.streak = 0
            if self.mode is frames.Mode.INIT:
                self.mode = frames.Mode.RUN
        else:
            self.streak += 1
        if not self.sto and self.controller_stopped and k < self.cfg.n_ticks - 1:
            self._safe_torque_off(k, "controller_stopped", "the controller reported SAFE_STOP "
                                  "(it stopped) before the last tick")
            self.flags |= frames.Fault.PEER_FAULT
        if not self.sto and self.streak >= self.cfg.cmd_timeout_cycles:
            self._safe_torque_off(k, "cmd_timeout", f"no valid FORCE_CMD for {self.streak} "
                                  "cycles")
        late = self.applied is None or self.applied.tick != k
        if late:
            self.flags |= frames.Fault.DEADLINE_MISS
        if fresh and self.applied is not None and self.applied.tick < k:
            self.flags |= frames.Fault.CMD_STALE
        if self.sto:
            self.flags |= frames.Fault.CMD_TIMEOUT
            return 0.0, -1, late
        if self.applied is None:
            return 0.0, -1, late
        return self.applied.force, self.applied.tick, late

    def _safe_torque_off(self, k: int, reason: str, why: str) -> None:
        self.sto = True
        self.mode = frames.Mode.SAFE_STOP
        last = self.applied.tick if self.applied else None
        self.sto_event = StoEvent(k, reason, last)
        self.sto_events.append(self.sto_event)
        log.error("drive: SAFE TORQUE OFF at tick %d: %s (last applied command answered "
                  "tick %s); force 0, latched until re-armed (SIGUSR1)", k, why, last)

    def status(self, k: int, alive: int) -> frames.Status:
        faults = self.flags | self.rx.take_flags()
        if self.sto:
            faults |= frames.Fault.CMD_TIMEOUT
        self.flags = frames.Fault(0)
        return frames.Status("DRIVE", self.mode, faults, k, alive)


# ------------------------------------------------------------------------ the loop


BUS_FAIL_S = 1.0  # receive errors this long without a good receive between: the bus is gone


class BusFailed(Exception):
    """The bus kept failing for BUS_FAIL_S: the run ends (force 0 by then: command
    timeout), exit code 1."""


def record_failed(error: str) -> None:
    """A drive's record stopped (ENOSPC ...): one line; the run goes on, exit code 1."""
    log.error("drive: the record stopped: %s; the run goes on, exit code 1", error)


class DriveNode:
    """The drive emulator on a bus: real-time or lockstep loop, record, summary."""

    def __init__(self, bus: can.BusABC, cfg: DriveConfig) -> None:
        self.bus, self.cfg = bus, cfg
        self.drive = Drive(cfg)
        self.plant = Plant(cfg.plant)
        self.rows: deque[tuple[object, ...]] = deque(maxlen=ROWS_KEPT)
        self.ticks = 0  # record rows produced (the record on disk has them all)
        self.compute = LatencyAccumulator()
        self.lateness = LatencyAccumulator()
        self.rtt = LatencyAccumulator()
        self.in_time = 0
        self.record: RecordStream | None = None
        self.tx_counts = {"FEEDBACK": 0, "DRIVE_STATUS": 0}
        self.status_alive = 0
        self.misses = 0
        self.late_ticks: list[int] = []
        self.t_start = time.monotonic()
        self.loop_s = 0.0
        self.stopped_early = False
        self.end_reason = ""
        self.tx_errors = 0
        self.recv_failing_since: int | None = None  # first of consecutive recv errors
        self.recv_error = ""

    def warm_up(self) -> None:
        """Run every per-tick code path once off the bus, so tick 0 is not slower."""
        scratch = Drive(self.cfg)
        cmd = frames.encode_force_command(frames.ForceCommand(0.0, 0, 0))
        scratch.on_message(can.Message(arbitration_id=cmd.arbitration_id, data=cmd.data,
                                       is_extended_id=False, timestamp=time.time()))
        scratch.decide(0, now_ns())
        frames.encode_status(scratch.status(0, 0))
        frames.encode_feedback(frames.Feedback(0.0, 0.0, 0), saturate=True)
        plant = Plant(self.cfg.plant)
        plant.friction(plant.advance(PlantState(), 0.0, self.cfg.dt))
        can.Message(arbitration_id=cmd.arbitration_id, data=cmd.data, is_extended_id=False)

    def open_record(self, path: Path | None) -> None:
        """Stream the per-tick record to `path` during the run."""
        if path is not None:
            self.record = RecordStream(path, RECORD_COLUMNS, on_error=record_failed)

    def _send(self, frame: frames.Frame, name: str) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                      is_extended_id=False))
        except (can.CanError, OSError) as exc:  # counted, a line (the first 20)
            self.tx_errors += 1
            if self.tx_errors <= 20:
                log.warning("drive: cannot send %s: %s", name, recv_error_text(exc))
            return
        self.tx_counts[name] += 1

    def _poll(self, timeout: float) -> None:
        msg = self._recv(timeout)
        while msg is not None:
            self.drive.on_message(msg)
            msg = self._recv(0.0)

    def _recv(self, timeout: float) -> can.Message | None:
        """`bus.recv`; a receive error (a datagram that is no CAN frame, the interface
        down) is counted as rejected RecvError and logged in one line, never a traceback:
        the drive's own supervision (command timeout: safe torque off) covers a bus gone,
        and errors lasting BUS_FAIL_S end the run (`BusFailed`, exit code 1)."""
        try:
            msg = self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:
            self.recv_error = recv_error_text(exc)
            self.drive.rx.reject("RecvError", f"bus receive failed: {self.recv_error}")
            now = now_ns()
            if self.recv_failing_since is None:
                self.recv_failing_since = now
            elif now - self.recv_failing_since > BUS_FAIL_S * 1e9:
                raise BusFailed(f"the bus failed: receive errors for {BUS_FAIL_S:g} s, "
                                f"last: {self.recv_error}") from None
            else:
                time.sleep(min(timeout, 0.001))  # a persistent error: do not spin
            return None
        self.recv_failing_since = None
        return msg

    def _publish(self, k: int, s: PlantState) -> int:
        """FEEDBACK(k) (and DRIVE_STATUS on its phase); returns the instant just before
        FEEDBACK went to the bus."""
        self.drive.k = k
        frame = frames.encode_feedback(frames.Feedback(s.x, s.v, k), saturate=True)
        sent = now_ns()
        self._send(frame, "FEEDBACK")
        if schedule.due("DRIVE_STATUS", k):
            self._send(frames.encode_status(self.drive.status(k, self.status_alive)),
                       "DRIVE_STATUS")
            self.status_alive += 1
        return sent

    def run(self) -> None:
        with gc_paused():
            self._run()

    def _run(self) -> None:
        cfg, dt = self.cfg, self.cfg.dt
        n = cfg.n_ticks
        spin = round(cfg.spin_us * 1e3)
        sched = Schedule.starting_now(cfg.rate_hz, round(cfg.start_delay * 1e9))
        realtime = cfg.mode == "realtime"
        s = PlantState(x=cfg.x0)
        t0 = time.monotonic()
        try:
            wake = wait_until(sched.due(0), spin, self._poll) if realtime else now_ns()
            lateness = wake - sched.due(0) if realtime else 0
            s = PlantState(s.x, s.v, s.z, s.ua, 0.0, s.h)
            fb_tx = self._publish(0, s)
            for k in range(n):
                if realtime:
                    deadline = sched.due(k + 1)
                    next_wake = wait_until(deadline, spin, self._poll)
                    self._poll(0.0)
                else:
                    deadline = None
                    self._wait_lockstep(k)
                    next_wake = now_ns()
                force, cmd_tick, late = self.drive.decide(k, deadline)
                if late:
                    self.misses += 1
                    if len(self.late_ticks) < 1000:
                        self.late_ticks.append(k)
                applied = self.drive.applied
                rx_ns = applied.arrival_ns if applied is not None and cmd_tick == k else -1
                friction = self.plant.friction(s)
                row = (k, s.t, s.x, s.v, s.z, force, friction, cmd_tick, int(late),
                       int(self.drive.mode), wake, lateness, fb_tx, fb_tx - wake, rx_ns)
                self.rows.append(row)
                self.ticks += 1
                self.compute.add(fb_tx - wake)
                self.lateness.add(lateness)
                if rx_ns >= 0:
                    self.in_time += 1
                    self.rtt.add(rx_ns - fb_tx)
                s = self.plant.advance(s, force, dt)
                if k + 1 < n:
                    wake = next_wake
                    lateness = wake - deadline if deadline is not None else 0
                    s = PlantState(s.x, s.v, s.z, s.ua, (k + 1) * dt, s.h)  # pin to the grid
                    fb_tx = self._publish(k + 1, s)
                if self.record is not None:  # after FEEDBACK(k + 1) is out: slack time
                    self.record.add(row)
                    self.record.pump()
        except Stop:
            self.stopped_early = True
            log.warning("drive: stopped by signal after %d of %d ticks", self.ticks, n)
        except BusFailed as exc:
            self.stopped_early = True
            self.end_reason = str(exc)
            log.error("drive: %s; the run ends after %d of %d ticks (force 0), exit code 1",
                      exc, self.ticks, n)
        finally:
            self.loop_s = time.monotonic() - t0

    def _wait_lockstep(self, k: int) -> None:
        """Receive until the command answering tick k has arrived (or the timeout)."""
        end = time.monotonic() + self.cfg.lockstep_timeout
        while self.drive.newest_tick < k:
            left = end - time.monotonic()
            if left <= 0:
                log.warning("drive: lockstep: no command for tick %d within %.1f s", k,
                            self.cfg.lockstep_timeout)
                return
            self._poll(min(left, 0.5))

    # ---------------------------------------------------------------- outputs

    def summary(self) -> DriveSummary:
        user, sys_ = cpu_times()
        return DriveSummary(
            node="drive", rate_hz=self.cfg.rate_hz, stopped_early=self.stopped_early,
            final_mode=self.drive.mode.name, rx=self.drive.rx.stats,
            tx={**self.tx_counts, "errors": self.tx_errors} if self.tx_errors
            else dict(self.tx_counts),
            compute_us=self.compute.stats(), cpu_user_s=user, cpu_sys_s=sys_,
            loop_s=self.loop_s, wall_s=time.monotonic() - self.t_start,
            mode=self.cfg.mode, ticks=self.ticks, ticks_planned=self.cfg.n_ticks,
            end_reason=self.end_reason, commands_dropped=self.drive.dropped_commands,
            deadline_misses=self.misses, late_ticks=list(self.late_ticks),
            sto=self.drive.sto_event, wakeup_lateness_us=self.lateness.stats(),
            rtt_us=self.rtt.stats(), commands_in_time=self.in_time,
            record_error=self.record.error if self.record is not None else None)

    def finish(self, summary: Path | None) -> None:
        """Close the record (complete), write the summary, log the receive statistics."""
        if self.record is not None:
            self.record.close()
        if summary is not None:
            write_json(summary, self.summary())
        for line in self.drive.rx.summary_lines():
            log.info("%s", line)

    def exit_code(self) -> int:
        """1 if the drive went to safe torque off during the run, its bus failed or its
        record stopped, else 0."""
        return 1 if self.drive.sto_events or self.end_reason or (
            self.record is not None and self.record.error) else 0


class OwnEmulator:
    """`plant_emulator.drives.EmulatorProfile` of this project's frames."""

    name = "friction-hil"
    #: Its options' defaults (dest -> value; None on the command line: not given).
    DEFAULTS: ClassVar[dict[str, object]] = {"rate": 1000.0, "cmd_timeout_cycles": 10,
                                             "spin_us": 200.0, "start_delay": 0.05}

    def config(self, args: Any, plant: Callable[[], PlantParams],
               usage: Callable[[str], NoReturn]) -> DriveConfig:
        if args.duration is None:
            usage("the following arguments are required: --duration")
        for dest, default in self.DEFAULTS.items():
            if getattr(args, dest) is None:
                setattr(args, dest, default)
        return DriveConfig(args.rate, args.duration, plant(), args.mode,
                           args.cmd_timeout_cycles, args.spin_us, args.lockstep_timeout,
                           args.start_delay, args.x0)

    def node(self, cfg: DriveConfig) -> Callable[[can.BusABC], DriveNode]:
        return partial(DriveNode, cfg=cfg)


EMULATOR_PROFILE = OwnEmulator()
