"""The controller as a CAN node: event-driven on the drive's feedback, through a drive
profile (`controller.drives`: this project's DBC frames, or CiA 402 over CANopen).

For each valid feedback of tick k the node computes the step at t = k dt against the
reference and has the profile send the force answering k, then whatever else the
profile sends in a cycle. Per cycle it records turnaround (feedback returned by recv ->
command sent) and compute time (recv -> just before send), both `time.perf_counter_ns`.

Faults (latched): no valid feedback for `stale_cycles` periods (or `stale_timeout` s),
whether it stopped or arrives invalid (rejected frames do not count), a hard limit
(|u| > force limit, x outside [x_min, x_max], |v| > v_max), or the drive reporting its
own fault or stop (PEER_FAULT): the node logs the reason, commands zero force on every
later cycle without stepping the law (integrator and estimates frozen) and sets mode
FAULT; the profile reports it (`Drive.on_fault`). It stays latched until a re-arm
request: SIGUSR1 (``kill -USR1 <pid>``), which starts the law afresh (integral 0,
estimates at theta0) and the stale timer; a cause still present latches again. (The
CiA 402 profile ends its session on a fault instead: zero torque, disable operation,
pre-operational; a new run with --fault-reset is its re-arm.)

On exit (the last tick, SIGTERM / SIGINT, idle, an exception) the profile commands zero
force and leaves the drive safe (`Drive.close`) before the bus closes, and the per-cycle
record is streamed to disk (at least every second) all along.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import can

from controller.bus.own import frames, schedule
from controller.bus.rejects import recv_error_text
from controller.bus.report import NodeSummary
from controller.drives.base import Drive, Sample, WireRange, check_limits
from controller.drives.own import RESYNC_PERIODS, WIRE, OwnDrive
from controller.fixed.registry import ControlSpec, build_controller
from controller.law.base import Controller
from controller.law.reference import reference_for
from controller.runtime.process import Stop, cpu_times
from controller.runtime.records import RecordStream, write_json
from controller.runtime.timing import (
    LOCKSTEP_WINDOW_S,
    ClockMap,
    LatencyAccumulator,
    LatencyStats,
    gc_paused,
    now_ns,
)

__all__ = ["RESYNC_PERIODS", "ControllerNode", "ControllerSummary", "FaultEvent", "Limits",
           "NodeConfig"]

log = logging.getLogger("controller")

BASE_COLUMNS = ("tick", "t", "x_meas", "v_meas", "xd", "vd", "xd_nom", "u", "u_sent", "mode",
                "faults", "rx_ns", "kernel_rx_ns", "tx_ns", "turnaround_ns", "compute_ns")
EXIT_OK, EXIT_FAULTED = 0, 1
#: The newest rows kept in memory (for tests and a post-mortem look); the record on disk
#: has them all and the summary's statistics are streamed, so memory stays flat.
ROWS_KEPT = 1024
#: Receive errors (``bus.recv`` raising: a malformed datagram, the interface down) for
#: this long without a frame between them: the bus is gone, the node ends (faulted).
BUS_FAIL_S = 1.0
#: A frame's kernel receive stamp is believed back to this long before it was read (older:
#: a wall-clock step since the ClockMap was taken; it counts as arriving this long before).
ARRIVAL_TRUST_NS = 1_000_000_000


@dataclass(frozen=True)
class FaultEvent:
    """A fault the controller latched: tick, fault flag name, reason, instant (perf ns)."""

    tick: int
    fault: str
    reason: str
    t_ns: int


@dataclass(frozen=True)
class ControllerSummary(NodeSummary):
    """controller.json: the node's counts, latencies and faults."""

    controller: str = ""
    cycles: int = 0
    last_tick: int | None = None
    latched: str | None = None
    fault_events: list[FaultEvent] = field(default_factory=list)
    behind: int = 0
    turnaround_us: LatencyStats | None = None
    rx_queue_us: LatencyStats | None = None
    profile: str = "friction-hil"
    record_error: str | None = None  # the record stopped (ENOSPC ...): errno and file
    drive: object | None = None  # the profile's own part (`Drive.summary`)


@dataclass(frozen=True)
class Limits:
    """The node's hard limits; exceeding one latches a fault with zero force.

    force: |u| above it latches LIMIT_FORCE (the law itself saturates at
    controller.force_limit; whichever is lower bounds the command). Every limit must lie
    inside the range the drive profile's wire carries (`check`; this project's frames:
    +-4 m and +-4 m/s, +-32768 N): a limit at or beyond it could never trip, since the
    senders saturate.
    """

    force: float = 100.0  # N
    x_min: float = -3.0  # m
    x_max: float = 3.0  # m
    v_max: float = 3.0  # m/s
    wire: WireRange = field(default=WIRE, compare=False, repr=False)

    def __post_init__(self) -> None:
        self.check(self.wire)

    def check(self, wire: WireRange) -> None:
        """ValueError unless every limit lies inside what `wire` carries."""
        check_limits(self.force, self.x_min, self.x_max, self.v_max, wire)
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min {self.x_min!r} m must be below x_max {self.x_max!r} m")


@dataclass(frozen=True)
class NodeConfig:
    """The control law (task, controller, rate, p.e., parameters, arithmetic) and the
    node's supervision settings. `ticks`: stop after answering tick ticks - 1 (None: run
    until stopped); `idle_exit`: stop after that many seconds without any frame;
    `wall_clock_ticks`: the drive's tick advances with the wall clock (real time; False
    in lockstep, where the drive waits for every answer: no deadline or queue flags, and
    the stale window is `lockstep_timeout` unless `stale_timeout` says otherwise).
    `relative_start`: the reference is relative to the position read at tick 0 (a real
    axis stands wherever it stands); `extent`: the (lowest, highest) position the task
    needs relative to its start, p.e. included (`reference.extent`): from the position
    at tick 0 it must lie inside [x_min, x_max], else LIMIT_POSITION latches at tick 0,
    before anything moves."""

    spec: ControlSpec
    ticks: int | None = None
    stale_cycles: int = 10
    stale_timeout: float | None = None
    limits: Limits = field(default_factory=Limits)
    idle_exit: float | None = None
    wall_clock_ticks: bool = True
    lockstep_timeout: float = LOCKSTEP_WINDOW_S
    relative_start: bool = False  # the task starts where the axis is at tick 0
    extent: tuple[float, float] | None = None  # the task's room (relative), checked at 0

    def __post_init__(self) -> None:
        if self.spec.rate_hz > schedule.MAX_LOOP_RATE_HZ:
            raise ValueError(f"rate {self.spec.rate_hz:g} Hz is above "
                             f"{schedule.MAX_LOOP_RATE_HZ:g} Hz, what the node loops and the "
                             "bus can carry (controller.bus.own.schedule)")
        if self.ticks is not None and self.ticks < 1:
            raise ValueError(f"ticks must be >= 1, got {self.ticks!r}")
        if not 1 <= self.stale_cycles < RESYNC_PERIODS:
            raise ValueError(f"stale cycles must be in 1..{RESYNC_PERIODS - 1} (beyond, the "
                             f"8-bit tick is ambiguous), got {self.stale_cycles!r}")
        for name in ("stale_timeout", "idle_exit", "lockstep_timeout"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name.replace('_', ' ')} must be a finite number > 0 s, "
                                 f"got {value!r}")

    @property
    def dt(self) -> float:
        return self.spec.dt

    @property
    def stale_s(self) -> float:
        if self.stale_timeout:
            return self.stale_timeout
        return self.stale_cycles * self.dt if self.wall_clock_ticks else self.lockstep_timeout


class ControlLaw:
    """The spec's controller and reference, stepped at t = tick * dt."""

    def __init__(self, spec: ControlSpec) -> None:
        self.dt = spec.dt
        self.spec = spec
        self.controller: Controller = build_controller(spec)
        self.reference = spec.reference()
        self.telemetry_keys = list(self.controller.telemetry())

    def reset(self) -> None:
        self.controller = build_controller(self.spec)

    def step(self, tick: int, x: float, v: float) -> tuple[float, float, float, float]:
        """(u, xd, vd, xd_nom) of tick `tick`."""
        t = tick * self.dt
        ref = self.reference.sample(t)
        u = self.controller.step(x, v, reference_for(self.controller, self.reference, t))
        return u, ref.xd, ref.vd, self.reference.nominal(t).xd


class ControllerNode:
    """Receive loop, supervision, the law's cycle, per-cycle record; the drive profile
    does the frames."""

    def __init__(self, bus: can.BusABC, cfg: NodeConfig, drive: Drive | None = None,
                 law: ControlLaw | None = None) -> None:
        self.bus, self.cfg = bus, cfg
        self.law = law if law is not None else ControlLaw(cfg.spec)  # law: e.g. identify
        self.period_ns = round(1e9 * cfg.dt)
        self.drive: Drive = drive if drive is not None else OwnDrive(
            bus, self.period_ns, cfg.wall_clock_ticks)
        cfg.limits.check(self.drive.wire)
        self.clock = ClockMap()
        self.mode = frames.Mode.INIT
        self.latched: frames.Fault = frames.Fault(0)
        self.fault_events: list[FaultEvent] = []
        self.flags = frames.Fault(0)
        self.tick: int | None = None  # newest valid feedback tick (the drive's tick)
        self.origin: float | None = None  # where the task starts (the position at tick 0)
        self.last_valid_ns: int | None = None
        self.rearm_requested = False
        self.behind = 0
        self.rows: deque[tuple[object, ...]] = deque(maxlen=ROWS_KEPT)
        self.cycles = 0  # rows produced (the record has them all)
        self.late = 0  # answers later than a period (real time)
        self.turnaround = LatencyAccumulator()
        self.compute = LatencyAccumulator()
        self.rx_queue = LatencyAccumulator()
        self.columns = (*BASE_COLUMNS, *self.law.telemetry_keys)
        self.record: RecordStream | None = None
        self.t_start = time.monotonic()
        self.loop_s = 0.0
        self.stopped_early = False
        self.done = False
        self.ever_faulted = False
        self.recv_errors = 0  # bus.recv raised (counted as rejected RecvError too)
        self.recv_failing_since: float | None = None  # first of consecutive errors
        self.recv_error = ""  # the newest receive error, one line

    @property
    def rx(self):  # -> Receiver of the profile (tests and summaries read its stats)
        return getattr(self.drive, "rx", None)

    # ------------------------------------------------------- what the profile reads

    def take_flags(self) -> frames.Fault:
        flags, self.flags = self.flags, frames.Fault(0)
        return flags

    def telemetry(self) -> dict[str, float]:
        return self.law.controller.telemetry()

    def warm_up(self) -> None:
        """Run every per-cycle code path once off the bus, so cycle 0 is not slower."""
        law = ControlLaw(self.cfg.spec)
        law.step(0, 0.0, 0.0)
        law.controller.telemetry()
        self.drive.warm_up()
        self.clock.to_mono_ns(time.time())

    def open_record(self, path: Path | None) -> None:
        """Stream the per-cycle record to `path` during the run."""
        if path is not None:
            self.record = RecordStream(path, self.columns, on_error=self._record_failed)

    def _record_failed(self, error: str) -> None:
        log.error("controller: the record stopped: %s; the run goes on, exit code 1", error)

    # ---------------------------------------------------------------- faults

    def latch(self, flag: frames.Fault, reason: str, send: bool = True) -> None:
        """Latch `flag`; the profile reports it at once unless in a cycle (`send`)."""
        if self.latched:
            return
        self.latched = flag
        self.ever_faulted = True
        self.mode = frames.Mode.FAULT
        tick = self.tick if self.tick is not None else -1
        self.fault_events.append(FaultEvent(tick, flag.name or "", reason, now_ns()))
        log.error("controller: LATCHED FAULT %s at tick %d: %s; %s", flag.name, tick, reason,
                  self.drive.rearm_hint)
        self.drive.on_fault(self, tick, send)

    def rearm(self) -> None:
        """Clear a latched fault and start the law afresh (integral 0, estimates theta0);
        the tick continues (the feedback's counter check is kept)."""
        self.rearm_requested = False
        if not self.latched:
            return
        if not self.drive.rearm():
            log.warning("controller: the %s profile cannot re-arm a running session; "
                        "restart the controller (with --fault-reset)", self.drive.profile)
            return
        log.warning("controller: re-armed (SIGUSR1) after %s at tick %s",
                    self.latched.name, self.tick)
        self.latched = frames.Fault(0)
        self.mode = frames.Mode.RUN if self.tick is not None else frames.Mode.INIT
        self.law.reset()
        self.last_valid_ns = now_ns()

    def _check_stale(self, t: int) -> None:
        """Stale or invalid: no valid feedback for stale_cycles periods (rejected
        feedback frames do not count as feedback) before `t`: the arrival of the frame in
        hand, or the end of a wait that received nothing. A pause of this process (a write
        blocked on the disk, a preempted vCPU) is not the bus going silent: the frames that
        queued meanwhile are judged by when they arrived, not by when they were read."""
        if self.last_valid_ns is not None and not self.latched \
                and t - self.last_valid_ns > self.cfg.stale_s * 1e9:
            silent_ms = (t - self.last_valid_ns) / 1e6
            window = (f"{self.cfg.stale_cycles} cycles / " if self.cfg.wall_clock_ticks
                      and not self.cfg.stale_timeout else "")
            self.latch(frames.Fault.FEEDBACK_STALE,
                       f"no valid {self.drive.feedback_name} for {silent_ms:.1f} ms "
                       f"(> {window}{self.cfg.stale_s * 1e3:.1f} ms)"
                       f", last tick {self.tick}{self.drive.invalid_note()}"
                       + (f"; the bus is failing: {self.recv_error}"
                          if self.recv_failing_since is not None else ""))

    # ---------------------------------------------------------------- receiving

    def _timeout(self) -> float:
        """Seconds until the next timer event (stale check, the profile's timer)."""
        t = now_ns()
        candidates = [0.5]
        if self.last_valid_ns is not None and not self.latched:
            candidates.append((self.last_valid_ns + self.cfg.stale_s * 1e9 - t) / 1e9)
        nxt = self.drive.next_timer_ns(t, self)
        if nxt is not None:
            candidates.append((nxt - t) / 1e9)
        return max(0.0, min(candidates))

    def run(self) -> None:
        """Bring the drive up, loop until the last tick, a signal or idle exit; then
        zero force and the drive left safe."""
        with gc_paused():  # close too: the collection at its exit can take tens of ms,
            try:             # which a drive would see as SYNC lost (a thread's SYNC)
                first = self.drive.open()
                if first is not None:
                    self._on_sample(first)
                self._run()
            finally:
                self.mode = frames.Mode.SAFE_STOP
                self.drive.close(self)
                reason = self.drive.take_peer_fault()  # an EMCY during the shutdown
                if reason is not None and not self.latched:
                    self.latch(frames.Fault.PEER_FAULT, reason)
                    self.mode = frames.Mode.SAFE_STOP

    def _run(self) -> None:
        t0 = time.monotonic()
        last_frame = time.monotonic()
        try:
            while not self.done and not self.drive.session_over:
                wait_from, timeout = now_ns(), self._timeout()
                try:
                    msg = self.bus.recv(timeout)
                except (can.CanError, OSError) as exc:
                    if self._recv_failed(exc):
                        break
                    continue
                self.recv_failing_since = None
                rx_ns = now_ns()
                if self.rearm_requested:
                    self.rearm()
                if msg is None:  # the socket stayed empty until the wait's end: judged there
                    self._on_timer(rx_ns, min(rx_ns, wait_from + round(timeout * 1e9)))
                    if self.record is not None:
                        self.record.pump()
                    if self.cfg.idle_exit and time.monotonic() - last_frame > self.cfg.idle_exit:
                        log.warning("controller: no frame for %.1f s; exiting",
                                    self.cfg.idle_exit)
                        break
                    continue
                last_frame = time.monotonic()
                arrival_ns = self.on_message(msg, rx_ns)
                self._on_timer(now_ns(), arrival_ns)
        except Stop:
            self.stopped_early = True
            log.warning("controller: stopped by signal after %d cycles", self.cycles)
        finally:
            self.loop_s = time.monotonic() - t0

    def _recv_failed(self, exc: BaseException) -> bool:
        """A receive error: counted (rejected RecvError) and logged in one line, never a
        traceback; True once errors have lasted BUS_FAIL_S with no frame between (the
        node latches a fault and ends)."""
        self.recv_error = text = recv_error_text(exc)
        self.recv_errors += 1
        stats = self.drive.stats
        stats.rejected["RecvError"] = stats.rejected.get("RecvError", 0) + 1
        if self.recv_errors <= 20:
            log.warning("controller: bus receive failed: %s [RecvError]", text)
        now = time.monotonic()
        if self.recv_failing_since is None:
            self.recv_failing_since = now
        else:
            time.sleep(0.001)  # a persistent error: do not spin
        self._on_timer(now_ns())
        if now - self.recv_failing_since >= BUS_FAIL_S:
            why = f"the bus failed: receive errors for {now - self.recv_failing_since:.1f} " \
                  f"s, last: {text}"
            self.latch(frames.Fault.FEEDBACK_STALE, why)
            log.error("controller: %s; ending", why)
            return True
        return False

    def _on_timer(self, t: int, stale_at: int | None = None) -> None:
        """The time-driven checks at `t` (now); staleness as of `stale_at` (default `t`)."""
        self._check_stale(t if stale_at is None else stale_at)
        self.drive.on_timer(t, self)
        self._take_peer_fault()

    def _take_peer_fault(self) -> None:
        reason = self.drive.take_peer_fault()
        if reason is not None and not self.latched:
            self.latch(frames.Fault.PEER_FAULT, reason)

    def on_message(self, msg: can.Message, rx_ns: int) -> int:
        """Handle a frame read at `rx_ns`; returns when it arrived (`arrival_ns`)."""
        arrival_ns = self.arrival_ns(msg, rx_ns)
        sample = self.drive.on_frame(msg, rx_ns)
        self._take_peer_fault()
        if sample is not None:
            self._on_sample(sample, arrival_ns)
        return arrival_ns

    def arrival_ns(self, msg: can.Message, rx_ns: int) -> int:
        """When `msg` reached this host, on the clock of `now_ns`: its kernel receive
        stamp, kept within [the last valid feedback's arrival, `rx_ns`] (the socket's
        queue is first in, first out) and at most ARRIVAL_TRUST_NS before `rx_ns`;
        `rx_ns` for a frame without a stamp."""
        if not msg.timestamp:
            return rx_ns
        low = rx_ns - ARRIVAL_TRUST_NS
        if self.last_valid_ns is not None:
            low = max(low, self.last_valid_ns)
        return min(rx_ns, max(low, self.clock.to_mono_ns(msg.timestamp)))

    def _on_sample(self, fb: Sample, arrival_ns: int | None = None) -> None:
        tick, rx_ns, kernel_ns = fb.tick, fb.rx_ns, fb.kernel_ns
        self.last_valid_ns = rx_ns if arrival_ns is None else arrival_ns
        self.tick = tick
        wall_clock = self.cfg.wall_clock_ticks  # lockstep has no deadlines to miss
        if wall_clock and rx_ns - kernel_ns > self.period_ns:  # a period in the queue
            self.behind += 1
            self.flags |= frames.Fault.CMD_STALE
        if self.mode is frames.Mode.INIT:
            self.mode = frames.Mode.RUN
        u = xd = vd = xd_nom = math.nan
        lim = self.cfg.limits
        was_latched = bool(self.latched)
        if not self.latched:
            if not lim.x_min <= fb.x <= lim.x_max:
                self.latch(frames.Fault.LIMIT_POSITION, f"x = {fb.x!r} m outside "
                           f"[{lim.x_min}, {lim.x_max}]", send=False)
            elif abs(fb.v) > lim.v_max:
                self.latch(frames.Fault.LIMIT_VELOCITY,
                           f"|v| = {abs(fb.v)!r} m/s > {lim.v_max}", send=False)
        if self.origin is None:
            self._start_at(fb.x)
        origin = self.origin or 0.0
        if not self.latched:
            if origin:  # (a zero origin changes no bit: the offline bench's trace)
                u, xd, vd, xd_nom = self.law.step(tick, fb.x - origin, fb.v)
                xd, xd_nom = xd + origin, xd_nom + origin
            else:
                u, xd, vd, xd_nom = self.law.step(tick, fb.x, fb.v)
            if not abs(u) <= lim.force:
                self.latch(frames.Fault.LIMIT_FORCE, f"|u| = {abs(u)!r} N > {lim.force}",
                           send=False)
        u_sent = 0.0 if self.latched else u
        compute = now_ns() - rx_ns
        self.drive.command(tick, u_sent)
        tx_ns = now_ns()
        if wall_clock and tx_ns - rx_ns > self.period_ns:
            self.flags |= frames.Fault.DEADLINE_MISS
            self.late += 1
        tele = self.law.controller.telemetry() if not self.latched else {}
        row = (tick, tick * self.cfg.dt, fb.x, fb.v, xd, vd, xd_nom,
               u, u_sent, int(self.mode), self.latched.value | self.flags.value,
               rx_ns, kernel_ns, tx_ns, tx_ns - rx_ns, compute,
               *(tele.get(key, math.nan) for key in self.law.telemetry_keys))
        self.rows.append(row)
        self.cycles += 1
        self.turnaround.add(tx_ns - rx_ns)
        self.compute.add(compute)
        self.rx_queue.add(rx_ns - kernel_ns)
        self.drive.after_cycle(tick, self, bool(self.latched) and not was_latched)
        if self.record is not None:
            self.record.add(row)
            self.record.pump()
        if self.cfg.ticks is not None and tick >= self.cfg.ticks - 1:
            self.done = True

    def _start_at(self, x: float) -> None:
        """The first sample: the task's origin, and its room inside the window."""
        self.origin = x if self.cfg.relative_start else 0.0
        lim, room = self.cfg.limits, self.cfg.extent
        if room is None or self.latched:
            return
        lo, hi = self.origin + room[0], self.origin + room[1]
        if lo < lim.x_min or hi > lim.x_max:
            self.latch(frames.Fault.LIMIT_POSITION,
                       f"the task from x = {self.origin * 1e3:.1f} mm needs [{lo * 1e3:.1f}, "
                       f"{hi * 1e3:.1f}] mm (p.e. included), outside the window "
                       f"[{lim.x_min * 1e3:g}, {lim.x_max * 1e3:g}] mm: nothing was moved",
                       send=False)

    # ---------------------------------------------------------------- outputs

    def summary(self) -> ControllerSummary:
        user, sys_ = cpu_times()
        return ControllerSummary(
            node="controller", rate_hz=self.cfg.spec.rate_hz, stopped_early=self.stopped_early,
            final_mode=self.mode.name, rx=self.drive.stats, tx=self.drive.tx,
            compute_us=self.compute.stats(), cpu_user_s=user, cpu_sys_s=sys_,
            loop_s=self.loop_s, wall_s=time.monotonic() - self.t_start,
            controller=self.cfg.spec.controller, cycles=self.cycles, last_tick=self.tick,
            latched=self.latched.name if self.latched else None,
            fault_events=list(self.fault_events), behind=self.behind,
            turnaround_us=self.turnaround.stats(), rx_queue_us=self.rx_queue.stats(),
            profile=self.drive.profile,
            record_error=self.record.error if self.record is not None else None,
            drive=self.drive.summary())

    def finish(self, summary: Path | None) -> None:
        """Close the record (complete), write the summary, log the receive statistics."""
        if self.record is not None:
            self.record.close()
        if summary is not None:
            write_json(summary, self.summary())
        rx = self.rx
        for line in (rx.summary_lines() if rx is not None else []):
            log.info("%s", line)

    def exit_code(self) -> int:
        """1 if the run faulted (a fault was latched, or no feedback came at all), else 0."""
        if self.ever_faulted or (self.record is not None and self.record.error):
            return EXIT_FAULTED
        if not self.cycles:
            log.error("controller: no valid %s received: nothing was controlled",
                      self.drive.feedback_name)
            return EXIT_FAULTED
        return EXIT_OK
