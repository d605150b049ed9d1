"""The controller as a CAN node: event-driven on FEEDBACK.

For each valid FEEDBACK(k) the node computes the step at t = k dt against the reference and
sends FORCE_CMD echoing k; CTRL_TELEMETRY pages and CTRL_STATUS follow on the phases of the
DBC's schedule (`controller.bus.schedule`: snapshot latched at k % 10 == 0, pages at
1..4, status at 5). Per cycle it records turnaround (FEEDBACK returned by recv -> FORCE_CMD
sent) and compute time (recv -> just before send), both `time.perf_counter_ns`.

The tick. FEEDBACK carries the drive's tick k modulo 256. A frame whose tick is not ahead
of the newest one (repeated, or 128..255 behind: late, reordered or replayed) is rejected
and counted by the receiver (`controller.bus.counters`), never unwrapped forward; a newer
one advances the tick by its distance, so the controller's tick is the drive's. After a
silence of 128 periods or more (wall clock, real time only) the distance is ambiguous: the
tick is re-established as the one nearest to what the wall clock says the drive is at.

Faults (latched): no valid FEEDBACK for `stale_cycles` periods (or `stale_timeout` s),
whether it stopped or arrives invalid (rejected frames do not count), a hard limit
(|u| > force limit, x outside [x_min, x_max], |v| > v_max), or the drive reporting
SAFE_STOP or FAULT in DRIVE_STATUS (PEER_FAULT): the node logs the reason, commands zero
force on every later cycle without stepping the law (integrator and estimates frozen),
sets mode FAULT and the fault flag in CTRL_STATUS (sent at once, then every 10 ticks, or
every 10 periods while no feedback comes). It stays latched until a re-arm request:
SIGUSR1 (``kill -USR1 <pid>``), which starts the law afresh (integral 0, estimates at
theta0) and the stale timer; a cause still present latches again.

On exit (the last tick, SIGTERM / SIGINT, idle, an exception) the node sends a zero-force
FORCE_CMD for the next tick and CTRL_STATUS SAFE_STOP before it closes the bus, and its
per-cycle record is streamed to disk (at least every second) all along.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from controller.bus import dbc, frames, schedule
from controller.bus.counters import TICK_MODULUS, Continuity, unwrap_tick
from controller.bus.receiver import Receiver
from controller.bus.report import NodeSummary
from controller.fixed.registry import ControlSpec, build_controller
from controller.law.base import Controller
from controller.law.reference import reference_for
from controller.runtime.process import Stop, cpu_times
from controller.runtime.records import RecordStream, write_json
from controller.runtime.timing import (
    ClockMap,
    LatencyStats,
    busy_wait,
    gc_paused,
    latency_stats,
    now_ns,
)

log = logging.getLogger("controller")

BASE_COLUMNS = ("tick", "t", "x_meas", "v_meas", "xd", "vd", "xd_nom", "u", "u_sent", "mode",
                "faults", "rx_ns", "kernel_rx_ns", "tx_ns", "turnaround_ns", "compute_ns")
TELEMETRY_KEYS = {frames.TelemetryItem.B_HAT: "b_hat", frames.TelemetryItem.ALPHA0_HAT:
                  "alpha0_hat", frames.TelemetryItem.ALPHA1_HAT: "alpha1_hat",
                  frames.TelemetryItem.F_HAT: "f_hat"}
#: A silence this long (in periods) makes the 8-bit tick ambiguous (half its modulus).
RESYNC_PERIODS = TICK_MODULUS // 2
_WIRE_FORCE = dbc.signal_format("FORCE_CMD", "Force")
_WIRE_X = dbc.signal_format("FEEDBACK", "Position")
_WIRE_V = dbc.signal_format("FEEDBACK", "Velocity")
EXIT_OK, EXIT_FAULTED = 0, 1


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


@dataclass(frozen=True)
class Limits:
    """The node's hard limits; exceeding one latches a fault with zero force.

    force: |u| above it latches LIMIT_FORCE (the law itself saturates at
    controller.force_limit; whichever is lower bounds the command). Every limit must lie
    inside the wire's range (FEEDBACK carries +-4 m and +-4 m/s, FORCE_CMD +-32768 N): a
    limit at or beyond it could never trip, since the senders saturate.
    """

    force: float = 100.0  # N
    x_min: float = -3.0  # m
    x_max: float = 3.0  # m
    v_max: float = 3.0  # m/s

    def __post_init__(self) -> None:
        checks = (
            ("force limit", self.force, 0.0, _WIRE_FORCE.maximum, "N", "FORCE_CMD.Force"),
            ("x_max", self.x_max, _WIRE_X.minimum, _WIRE_X.maximum, "m", "FEEDBACK.Position"),
            ("x_min", self.x_min, _WIRE_X.minimum, _WIRE_X.maximum, "m", "FEEDBACK.Position"),
            ("v_max", self.v_max, 0.0, _WIRE_V.maximum, "m/s", "FEEDBACK.Velocity"),
        )
        for name, value, lo, hi, unit, signal in checks:
            if not (math.isfinite(value) and lo < value < hi):
                raise ValueError(f"{name} {value!r} {unit} must be finite and inside "
                                 f"({lo:g}, {hi:g}) {unit}, the range {signal} carries "
                                 "(a limit at or beyond it can never trip)")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min {self.x_min!r} m must be below x_max {self.x_max!r} m")


@dataclass(frozen=True)
class NodeConfig:
    """The control law (task, controller, rate, p.e., parameters, arithmetic) and the
    node's supervision settings. `ticks`: stop after answering tick ticks - 1 (None: run
    until stopped); `idle_exit`: stop after that many seconds without any frame;
    `wall_clock_ticks`: the drive's tick advances with the wall clock (real time; False
    in lockstep, where the drive waits for every answer)."""

    spec: ControlSpec
    ticks: int | None = None
    stale_cycles: int = 10
    stale_timeout: float | None = None
    limits: Limits = field(default_factory=Limits)
    idle_exit: float | None = None
    overruns: dict[int, int] = field(default_factory=dict)  # tick -> busy-wait us (tests)
    wall_clock_ticks: bool = True

    def __post_init__(self) -> None:
        if self.spec.rate_hz > schedule.MAX_LOOP_RATE_HZ:
            raise ValueError(f"rate {self.spec.rate_hz:g} Hz is above "
                             f"{schedule.MAX_LOOP_RATE_HZ:g} Hz, what the node loops and the "
                             "bus can carry (controller.bus.schedule)")
        if self.ticks is not None and self.ticks < 1:
            raise ValueError(f"ticks must be >= 1, got {self.ticks!r}")
        if not 1 <= self.stale_cycles < RESYNC_PERIODS:
            raise ValueError(f"stale cycles must be in 1..{RESYNC_PERIODS - 1} (beyond, the "
                             f"8-bit tick is ambiguous), got {self.stale_cycles!r}")
        for name in ("stale_timeout", "idle_exit"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name.replace('_', ' ')} must be a finite number > 0 s, "
                                 f"got {value!r}")

    @property
    def dt(self) -> float:
        return self.spec.dt

    @property
    def stale_s(self) -> float:
        return self.stale_timeout if self.stale_timeout else self.stale_cycles * self.dt


def parse_overrun(text: str) -> tuple[int, int]:
    """``TICK:US`` -> (tick, microseconds): tick >= 0, microseconds > 0."""
    try:
        tick, us = (int(part) for part in text.split(":"))
    except ValueError:
        raise ValueError(f"overrun {text!r}: expected TICK:US (integers)") from None
    if tick < 0 or us <= 0:
        raise ValueError(f"overrun {text!r}: TICK must be >= 0 and US > 0")
    return tick, us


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
    """Receive loop, supervision, sending, per-cycle record."""

    def __init__(self, bus: can.BusABC, cfg: NodeConfig) -> None:
        self.bus, self.cfg = bus, cfg
        self.law = ControlLaw(cfg.spec)
        self.rx = Receiver("controller", {frames.FORCE_CMD_ID, frames.CTRL_STATUS_ID,
                                          frames.TELEMETRY_ID}, log)
        self.clock = ClockMap()
        self.period_ns = round(1e9 * cfg.dt)
        self.heartbeat_ns = schedule.STATUS_PERIOD * self.period_ns  # CTRL_STATUS while faulted
        self.mode = frames.Mode.INIT
        self.latched: frames.Fault = frames.Fault(0)
        self.fault_events: list[FaultEvent] = []
        self.flags = frames.Fault(0)
        self.tick: int | None = None  # newest valid feedback tick (the drive's tick)
        self.last_valid_ns: int | None = None
        self.expected_tick: int | None = None  # after a long silence: the wall clock's tick
        self.invalid_streak = 0  # rejected FEEDBACK frames since the last valid one
        self.last_invalid: str | None = None
        self.alive = {"FORCE_CMD": 0, "CTRL_STATUS": 0, "CTRL_TELEMETRY": 0}
        self.tx = dict.fromkeys(self.alive, 0)
        self.snapshot: frames.Telemetry | None = None
        self.next_heartbeat_ns: int | None = None
        self.rearm_requested = False
        self.behind = 0
        self.rows: list[tuple[object, ...]] = []
        self.columns = (*BASE_COLUMNS, *self.law.telemetry_keys)
        self.record: RecordStream | None = None
        self.drive_mode: frames.Mode | None = None
        self.t_start = time.monotonic()
        self.loop_s = 0.0
        self.stopped_early = False
        self.done = False
        self.ever_faulted = False

    def warm_up(self) -> None:
        """Run every per-cycle code path once off the bus, so cycle 0 is not slower."""
        law = ControlLaw(self.cfg.spec)
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, 0))
        scratch = Receiver("warm-up", set(), log)
        scratch.receive(can.Message(arbitration_id=fb.arbitration_id, data=fb.data,
                                    is_extended_id=False, timestamp=time.time()))
        u, *_ = law.step(0, 0.0, 0.0)
        law.controller.telemetry()
        frames.encode_force_command(frames.ForceCommand(u, 0, 0), saturate=True)
        frames.encode_telemetry_page(frames.TelemetryPage(frames.TelemetryItem.B_HAT, 0.0, 0,
                                                          0), saturate=True)
        frames.encode_status(frames.Status("CONTROLLER", self.mode, frames.Fault(0), 0, 0))
        self.clock.to_mono_ns(time.time())

    def open_record(self, path: Path | None) -> None:
        """Stream the per-cycle record to `path` during the run."""
        if path is not None:
            self.record = RecordStream(path, self.columns)

    # ---------------------------------------------------------------- sending

    def _send(self, frame: frames.Frame, name: str) -> None:
        self.bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                  is_extended_id=False))
        self.tx[name] += 1

    def _next_alive(self, name: str) -> int:
        a = self.alive[name]
        self.alive[name] = a + 1
        return a

    def _send_status(self, tick: int) -> None:
        faults = self.latched | self.flags | self.rx.take_flags()
        self.flags = frames.Fault(0)
        status = frames.Status("CONTROLLER", self.mode, faults, tick,
                               self._next_alive("CTRL_STATUS"))
        self._send(frames.encode_status(status), "CTRL_STATUS")

    def _send_periodic(self, tick: int) -> None:
        """Telemetry pages and CTRL_STATUS on their schedule phases."""
        if tick % schedule.TELEMETRY_PERIOD == 0:
            tele = {} if self.latched else self.law.controller.telemetry()
            v = {item: float(tele.get(key, 0.0)) for item, key in TELEMETRY_KEYS.items()}
            self.snapshot = frames.Telemetry(v[frames.TelemetryItem.B_HAT],
                                             v[frames.TelemetryItem.ALPHA0_HAT],
                                             v[frames.TelemetryItem.ALPHA1_HAT],
                                             v[frames.TelemetryItem.F_HAT], tick)
        if self.snapshot is not None:
            for item in frames.TelemetryItem:
                if schedule.due(f"CTRL_TELEMETRY[{item.name}]", tick):
                    page = frames.telemetry_pages(self.snapshot, 0)[item.value]
                    page = frames.TelemetryPage(page.item, page.value, page.tick,
                                                self._next_alive("CTRL_TELEMETRY"))
                    self._send(frames.encode_telemetry_page(page, saturate=True),
                               "CTRL_TELEMETRY")
        if schedule.due("CTRL_STATUS", tick):
            self._send_status(tick)

    def send_safe_stop(self) -> None:
        """Zero force for the next tick and CTRL_STATUS SAFE_STOP: the node is leaving."""
        nxt = self.tick + 1 if self.tick is not None else 0
        self.mode = frames.Mode.SAFE_STOP
        try:
            cmd = frames.ForceCommand(0.0, nxt, self._next_alive("FORCE_CMD"))
            self._send(frames.encode_force_command(cmd), "FORCE_CMD")
            self._send_status(nxt)
        except (can.CanError, OSError) as exc:  # the bus itself failed: nothing to send on
            log.error("controller: could not send the final zero force: %s", exc)
            return
        log.info("controller: sent zero force for tick %d and SAFE_STOP before exiting", nxt)

    # ---------------------------------------------------------------- faults

    def latch(self, flag: frames.Fault, reason: str, send: bool = True) -> None:
        """Latch `flag`; CTRL_STATUS goes out at once unless the caller sends it."""
        if self.latched:
            return
        self.latched = flag
        self.ever_faulted = True
        self.mode = frames.Mode.FAULT
        tick = self.tick if self.tick is not None else -1
        self.fault_events.append(FaultEvent(tick, flag.name or "", reason, now_ns()))
        log.error("controller: LATCHED FAULT %s at tick %d: %s; commanding zero force "
                  "until re-armed (SIGUSR1)", flag.name, tick, reason)
        if send:
            self._send_status(max(tick, 0))
        self.next_heartbeat_ns = now_ns() + self.heartbeat_ns

    def rearm(self) -> None:
        """Clear a latched fault and start the law afresh (integral 0, estimates theta0);
        the tick continues (FEEDBACK's counter check is kept)."""
        self.rearm_requested = False
        if not self.latched:
            return
        log.warning("controller: re-armed (SIGUSR1) after %s at tick %s",
                    self.latched.name, self.tick)
        self.latched = frames.Fault(0)
        self.mode = frames.Mode.RUN if self.tick is not None else frames.Mode.INIT
        self.law.reset()
        for arbitration_id in (frames.DRIVE_STATUS_ID,):
            self.rx.alive.reset(arbitration_id)
        self.invalid_streak = 0
        self.last_valid_ns = now_ns()
        self.next_heartbeat_ns = None

    def _check_stale(self, t: int) -> None:
        """Stale or invalid: no valid FEEDBACK for stale_cycles periods (rejected FEEDBACK
        frames do not count as feedback)."""
        if self.last_valid_ns is not None and not self.latched \
                and t - self.last_valid_ns > self.cfg.stale_s * 1e9:
            invalid = (f", {self.invalid_streak} invalid FEEDBACK frames rejected meanwhile "
                       f"(last: {self.last_invalid})" if self.invalid_streak else "")
            self.latch(frames.Fault.FEEDBACK_STALE,
                       f"no valid FEEDBACK for {(t - self.last_valid_ns) / 1e6:.1f} ms "
                       f"(> {self.cfg.stale_cycles} cycles / {self.cfg.stale_s * 1e3:.1f} ms)"
                       f", last tick {self.tick}{invalid}")

    # ---------------------------------------------------------------- receiving

    def _timeout(self) -> float:
        """Seconds until the next timer event (stale check, heartbeat, idle exit)."""
        t = now_ns()
        candidates = [0.5]
        if self.last_valid_ns is not None and not self.latched:
            candidates.append((self.last_valid_ns + self.cfg.stale_s * 1e9 - t) / 1e9)
        if self.next_heartbeat_ns is not None:
            candidates.append((self.next_heartbeat_ns - t) / 1e9)
        return max(0.0, min(candidates))

    def run(self) -> None:
        """The loop until the last tick, a signal or idle exit; then zero force."""
        try:
            with gc_paused():
                self._run()
        finally:
            self.send_safe_stop()

    def _run(self) -> None:
        t0 = time.monotonic()
        last_frame = time.monotonic()
        try:
            while not self.done:
                msg = self.bus.recv(self._timeout())
                rx_ns = now_ns()
                if self.rearm_requested:
                    self.rearm()
                if msg is None:
                    self._on_timer(rx_ns)
                    if self.record is not None:
                        self.record.pump()
                    if self.cfg.idle_exit and time.monotonic() - last_frame > self.cfg.idle_exit:
                        log.warning("controller: no frame for %.1f s; exiting",
                                    self.cfg.idle_exit)
                        break
                    continue
                last_frame = time.monotonic()
                self.on_message(msg, rx_ns)
                self._on_timer(now_ns())
        except Stop:
            self.stopped_early = True
            log.warning("controller: stopped by signal after %d cycles", len(self.rows))
        finally:
            self.loop_s = time.monotonic() - t0

    def _on_timer(self, t: int) -> None:
        self._check_stale(t)
        if self.next_heartbeat_ns is not None and t >= self.next_heartbeat_ns:
            if self.latched and (self.last_valid_ns is None
                                 or t - self.last_valid_ns > self.heartbeat_ns):
                self._send_status(self.tick % TICK_MODULUS if self.tick is not None else 0)
            self.next_heartbeat_ns = t + self.heartbeat_ns if self.latched else None

    def on_message(self, msg: can.Message, rx_ns: int) -> None:
        if msg.arbitration_id == frames.FEEDBACK_ID:
            self._resync_after_silence(rx_ns)
        got = self.rx.receive(msg)
        if got is None:
            if msg.arbitration_id == frames.FEEDBACK_ID and self.rx.last_reject is not None:
                self.invalid_streak += 1  # reported with the stale latch
                self.last_invalid = self.rx.last_reject
            self.rx.last_reject = None
            return
        frame, result = got
        if isinstance(frame, frames.Feedback):
            tick = self._full_tick(frame, result)
            if tick is not None:
                self._on_feedback(frame, tick, msg, rx_ns)
        elif isinstance(frame, frames.Status):
            self._on_drive_status(frame)

    def _resync_after_silence(self, rx_ns: int) -> None:
        """After RESYNC_PERIODS of silence in real time, FEEDBACK's distance is ambiguous:
        forget its counter and expect the tick the wall clock gives."""
        if (self.cfg.wall_clock_ticks and self.tick is not None
                and self.last_valid_ns is not None
                and rx_ns - self.last_valid_ns >= RESYNC_PERIODS * self.period_ns):
            self.expected_tick = self.tick + round((rx_ns - self.last_valid_ns)
                                                   / self.period_ns)
            self.rx.alive.reset(frames.FEEDBACK_ID)

    def _full_tick(self, fb: frames.Feedback, result: object) -> int | None:
        """The drive's tick of an accepted FEEDBACK (None: refused as not newer)."""
        if self.tick is None:
            return fb.tick
        status = getattr(result, "status", None)
        if status is Continuity.FIRST and self.expected_tick is not None:
            tick = unwrap_tick(self.expected_tick + TICK_MODULUS // 2, fb.tick)
            expected, self.expected_tick = self.expected_tick, None
            if tick <= self.tick:
                self.rx.reject("Older", f"FEEDBACK (0x{frames.FEEDBACK_ID:03X}): tick "
                               f"{tick} after a silence is not after {self.tick}")
                return None
            log.warning("controller: FEEDBACK after a silence of >= %d periods: tick %d "
                        "(wall clock expects %d)", RESYNC_PERIODS, tick, expected)
            return tick
        return self.tick + getattr(result, "advance", 0)

    def _on_drive_status(self, frame: frames.Status) -> None:
        if frame.mode != self.drive_mode:
            log.info("controller: drive reports mode %s faults %s at tick %d",
                     frame.mode.name, frame.faults, frame.tick)
            self.drive_mode = frame.mode
        if frame.mode in (frames.Mode.SAFE_STOP, frames.Mode.FAULT) and not self.latched:
            self.latch(frames.Fault.PEER_FAULT, f"the drive reports {frame.mode.name} "
                       f"(faults {frame.faults}) at its tick {frame.tick}")

    def _on_feedback(self, fb: frames.Feedback, tick: int, msg: can.Message, rx_ns: int
                     ) -> None:
        self.invalid_streak = 0
        self.last_valid_ns = rx_ns
        self.tick = tick
        kernel_ns = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else rx_ns
        if rx_ns - kernel_ns > self.period_ns:  # waited a period in the queue: behind
            self.behind += 1
            self.flags |= frames.Fault.CMD_STALE
        if self.mode is frames.Mode.INIT:
            self.mode = frames.Mode.RUN
        u = xd = vd = xd_nom = math.nan
        lim = self.cfg.limits
        was_latched = bool(self.latched)
        if not self.latched:
            if not lim.x_min <= fb.position <= lim.x_max:
                self.latch(frames.Fault.LIMIT_POSITION, f"x = {fb.position!r} m outside "
                           f"[{lim.x_min}, {lim.x_max}]", send=False)
            elif abs(fb.velocity) > lim.v_max:
                self.latch(frames.Fault.LIMIT_VELOCITY,
                           f"|v| = {abs(fb.velocity)!r} m/s > {lim.v_max}", send=False)
        if not self.latched:
            u, xd, vd, xd_nom = self.law.step(tick, fb.position, fb.velocity)
            if not abs(u) <= lim.force:
                self.latch(frames.Fault.LIMIT_FORCE, f"|u| = {abs(u)!r} N > {lim.force}",
                           send=False)
        u_sent = 0.0 if self.latched else u
        cmd = frames.ForceCommand(u_sent, tick, self._next_alive("FORCE_CMD"))
        frame = frames.encode_force_command(cmd, saturate=True)
        if tick in self.cfg.overruns:
            busy_wait(1000 * self.cfg.overruns[tick])
        compute = now_ns() - rx_ns
        self._send(frame, "FORCE_CMD")
        tx_ns = now_ns()
        if tx_ns - rx_ns > self.period_ns:
            self.flags |= frames.Fault.DEADLINE_MISS
        if self.latched and not was_latched:
            self._send_status(tick)
        tele = self.law.controller.telemetry() if not self.latched else {}
        row = (tick, tick * self.cfg.dt, fb.position, fb.velocity, xd, vd, xd_nom,
               u, u_sent, int(self.mode), self.latched.value | self.flags.value,
               rx_ns, kernel_ns, tx_ns, tx_ns - rx_ns, compute,
               *(tele.get(key, math.nan) for key in self.law.telemetry_keys))
        self.rows.append(row)
        self._send_periodic(tick)
        if self.record is not None:
            self.record.add(row)
            self.record.pump()
        if self.cfg.ticks is not None and tick >= self.cfg.ticks - 1:
            self.done = True

    # ---------------------------------------------------------------- outputs

    def summary(self) -> ControllerSummary:
        idx = {name: i for i, name in enumerate(self.columns)}
        turn = [r[idx["turnaround_ns"]] for r in self.rows]
        comp = [r[idx["compute_ns"]] for r in self.rows]
        queue = [r[idx["rx_ns"]] - r[idx["kernel_rx_ns"]] for r in self.rows]
        user, sys_ = cpu_times()
        return ControllerSummary(
            node="controller", rate_hz=self.cfg.spec.rate_hz, stopped_early=self.stopped_early,
            final_mode=self.mode.name, rx=self.rx.stats, tx=dict(self.tx),
            compute_us=latency_stats(comp), cpu_user_s=user, cpu_sys_s=sys_,
            loop_s=self.loop_s, wall_s=time.monotonic() - self.t_start,
            controller=self.cfg.spec.controller, cycles=len(self.rows), last_tick=self.tick,
            latched=self.latched.name if self.latched else None,
            fault_events=list(self.fault_events), behind=self.behind,
            turnaround_us=latency_stats(turn), rx_queue_us=latency_stats(queue))

    def finish(self, summary: Path | None) -> None:
        """Close the record (complete), write the summary, log the receive statistics."""
        if self.record is not None:
            self.record.close()
        if summary is not None:
            write_json(summary, self.summary())
        for line in self.rx.summary_lines():
            log.info("%s", line)

    def exit_code(self) -> int:
        """1 if the run faulted (a fault was latched, or no FEEDBACK came at all), else 0."""
        if self.ever_faulted:
            return EXIT_FAULTED
        if not self.rows:
            log.error("controller: no valid FEEDBACK received: nothing was controlled")
            return EXIT_FAULTED
        return EXIT_OK
