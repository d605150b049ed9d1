"""The ``friction-hil`` drive profile: this project's own DBC frames (`dbc/friction_hil.dbc`).

The drive sends FEEDBACK(k) every tick and DRIVE_STATUS on its phase; the controller
answers FORCE_CMD echoing k, with CTRL_TELEMETRY pages and CTRL_STATUS on the phases of
the DBC's schedule (`controller.bus.own.schedule`: snapshot latched at k % 10 == 0, pages at
1..4, status at 5).

The tick. FEEDBACK carries the drive's tick k modulo 256. A frame whose tick is not ahead
of the newest one (repeated, or 128..255 behind: late, reordered or replayed) is rejected
and counted by the receiver (`controller.bus.own.counters`), never unwrapped forward; a newer
one advances the tick by its distance, so the controller's tick is the drive's. After a
silence of 128 periods or more (wall clock, real time only) the distance is ambiguous: the
tick is re-established as the one nearest to what the wall clock says the drive is at.

The drive reporting SAFE_STOP or FAULT in DRIVE_STATUS is a peer fault. A faulted node
sends CTRL_STATUS at once, then every 10 ticks (or every 10 periods while no feedback
comes). Leaving, the node sends a zero-force FORCE_CMD for the next tick and CTRL_STATUS
SAFE_STOP.
"""

from __future__ import annotations

import logging
import time
from typing import Any, ClassVar

import can

from controller.bus.own import dbc, frames, schedule
from controller.bus.own.counters import TICK_MODULUS, Continuity, unwrap_tick
from controller.bus.own.receiver import Receiver
from controller.bus.rejects import RxStats
from controller.drives.base import HardLimits, NodeState, Sample, WireRange
from controller.runtime.timing import ClockMap, now_ns

log = logging.getLogger("controller")

PROFILE = "friction-hil"
#: A silence this long (in periods) makes the 8-bit tick ambiguous (half its modulus).
RESYNC_PERIODS = TICK_MODULUS // 2
#: A FEEDBACK may be this many periods further ahead than the time between its kernel
#: timestamp and the previous valid one's (send jitter of the two) and, in real time,
#: than the drive's clock (`OwnDrive.drive_origin`); beyond both, the drive could not have
#: sent it (its tick advances one a period): it is a second sender's.
MAX_LEAD_PERIODS = 3
TELEMETRY_KEYS = {frames.TelemetryItem.B_HAT: "b_hat", frames.TelemetryItem.ALPHA0_HAT:
                  "alpha0_hat", frames.TelemetryItem.ALPHA1_HAT: "alpha1_hat",
                  frames.TelemetryItem.F_HAT: "f_hat"}
_FX = dbc.signal_format("FEEDBACK", "Position")
_FV = dbc.signal_format("FEEDBACK", "Velocity")
_FU = dbc.signal_format("FORCE_CMD", "Force")
#: FEEDBACK carries +-4 m and +-4 m/s, FORCE_CMD +-32768 N.
WIRE = WireRange(_FX.maximum, _FV.maximum, _FU.maximum,
                 "FEEDBACK.Position / FEEDBACK.Velocity / FORCE_CMD.Force")


class OwnDrive:
    """The drive emulator's own frames (or any drive speaking the DBC)."""

    profile = PROFILE
    wire = WIRE
    feedback_name = "FEEDBACK"
    rearm_hint = "commanding zero force until re-armed (SIGUSR1)"
    session_over = False  # the drive runs by itself: the session ends with the node

    def __init__(self, bus: can.BusABC, period_ns: int, wall_clock_ticks: bool = True
                 ) -> None:
        self.bus = bus
        self.period_ns = period_ns
        self.wall_clock_ticks = wall_clock_ticks
        self.heartbeat_ns = schedule.STATUS_PERIOD * period_ns  # CTRL_STATUS while faulted
        self.rx = Receiver("controller", {frames.FORCE_CMD_ID, frames.CTRL_STATUS_ID,
                                          frames.TELEMETRY_ID}, log)
        self.clock = ClockMap()
        self.tick: int | None = None  # newest valid feedback tick (the drive's tick)
        self.last_valid_ns: int | None = None
        self.expected_tick: int | None = None  # after a long silence: the wall clock's tick
        self.invalid_streak = 0  # rejected FEEDBACK frames since the last valid one
        self.last_invalid: str | None = None
        self.alive = {"FORCE_CMD": 0, "CTRL_STATUS": 0, "CTRL_TELEMETRY": 0}
        self._tx = dict.fromkeys(self.alive, 0)
        self.snapshot: frames.Telemetry | None = None
        self.drive_mode: frames.Mode | None = None
        self.peer_fault: str | None = None
        self.next_heartbeat_ns: int | None = None
        self.tx_errors = 0
        self.last_valid_stamp: float | None = None  # kernel timestamp of that FEEDBACK
        #: The drive's clock as its FEEDBACK shows it: the least (kernel timestamp - tick
        #: x period) of the valid ones [s]; a real-time drive sends tick k no earlier than
        #: this plus k periods (a late frame and the burst that catches up never earlier).
        self.drive_origin: float | None = None

    @property
    def stats(self) -> RxStats:
        return self.rx.stats

    @property
    def tx(self) -> dict[str, int]:
        return {**self._tx, "errors": self.tx_errors} if self.tx_errors else dict(self._tx)

    def warm_up(self) -> None:
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, 0))
        scratch = Receiver("warm-up", set(), log)
        scratch.receive(can.Message(arbitration_id=fb.arbitration_id, data=fb.data,
                                    is_extended_id=False, timestamp=time.time()))
        frames.encode_force_command(frames.ForceCommand(0.0, 0, 0), saturate=True)
        frames.encode_telemetry_page(frames.TelemetryPage(frames.TelemetryItem.B_HAT, 0.0, 0,
                                                          0), saturate=True)
        frames.encode_status(frames.Status("CONTROLLER", frames.Mode.INIT, frames.Fault(0),
                                           0, 0))
        self.clock.to_mono_ns(time.time())

    def open(self) -> Sample | None:
        return None  # the drive runs by itself; its first FEEDBACK starts the loop

    # ---------------------------------------------------------------- sending

    def _send(self, frame: frames.Frame, name: str) -> None:
        """One frame out; a send error (the bus gone, a full queue) is counted and logged
        in one line: the drive's command timeout and the node's stale check cover it."""
        try:
            self.bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                      is_extended_id=False))
        except (can.CanError, OSError) as exc:
            self.tx_errors += 1
            if self.tx_errors <= 20:
                log.warning("controller: cannot send %s: %s", name, exc)
            return
        self._tx[name] += 1

    def _next_alive(self, name: str) -> int:
        a = self.alive[name]
        self.alive[name] = a + 1
        return a

    def send_status(self, tick: int, node: NodeState) -> None:
        faults = node.latched | node.take_flags() | self.rx.take_flags()
        status = frames.Status("CONTROLLER", node.mode, faults, tick,
                               self._next_alive("CTRL_STATUS"))
        self._send(frames.encode_status(status), "CTRL_STATUS")

    def command(self, tick: int, force: float) -> None:
        cmd = frames.ForceCommand(force, tick, self._next_alive("FORCE_CMD"))
        self._send(frames.encode_force_command(cmd, saturate=True), "FORCE_CMD")

    def after_cycle(self, tick: int, node: NodeState, latched_now: bool) -> None:
        """CTRL_STATUS at once if the node latched in this cycle; telemetry pages and
        CTRL_STATUS on their schedule phases."""
        if latched_now:
            self.send_status(tick, node)
        if tick % schedule.TELEMETRY_PERIOD == 0:
            tele = {} if node.latched else node.telemetry()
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
            self.send_status(tick, node)

    def on_fault(self, node: NodeState, tick: int, immediate: bool) -> None:
        """CTRL_STATUS at once (between cycles; in a cycle it follows the command), then
        every 10 periods while no feedback comes."""
        if immediate:
            self.send_status(max(tick, 0), node)
        self.next_heartbeat_ns = now_ns() + self.heartbeat_ns

    def next_timer_ns(self, now: int, node: NodeState) -> int | None:
        return self.next_heartbeat_ns

    def on_timer(self, now: int, node: NodeState) -> None:
        """A faulted node's CTRL_STATUS every 10 periods while no feedback comes."""
        if self.next_heartbeat_ns is not None and now >= self.next_heartbeat_ns:
            if node.latched and (self.last_valid_ns is None
                                 or now - self.last_valid_ns > self.heartbeat_ns):
                self.send_status(self.tick % TICK_MODULUS if self.tick is not None else 0,
                                 node)
            self.next_heartbeat_ns = now + self.heartbeat_ns if node.latched else None

    def close(self, node: NodeState) -> None:
        """Zero force for the next tick and CTRL_STATUS SAFE_STOP: the node is leaving."""
        nxt = self.tick + 1 if self.tick is not None else 0
        errors = self.tx_errors
        self.command(nxt, 0.0)
        self.send_status(nxt, node)
        if self.tx_errors > errors:  # the bus itself failed: nothing to send on
            log.error("controller: could not send the final zero force")
            return
        log.info("controller: sent zero force for tick %d and SAFE_STOP before exiting", nxt)

    def rearm(self) -> bool:
        self.rx.alive.reset(frames.DRIVE_STATUS_ID)
        self.invalid_streak = 0
        self.next_heartbeat_ns = None
        self.peer_fault = None
        return True

    def take_peer_fault(self) -> str | None:
        fault, self.peer_fault = self.peer_fault, None
        return fault

    def invalid_note(self) -> str:
        if not self.invalid_streak:
            return ""
        return (f", {self.invalid_streak} invalid FEEDBACK frames rejected meanwhile "
                f"(last: {self.last_invalid})")

    def summary(self) -> None:
        return None  # the frames' counts are the node's own (rx, tx)

    # ---------------------------------------------------------------- receiving

    def on_frame(self, msg: can.Message, rx_ns: int) -> Sample | None:
        if msg.arbitration_id == frames.FEEDBACK_ID:
            self._resync_after_silence(rx_ns)
        got = self.rx.receive(msg)
        if got is None:
            if msg.arbitration_id == frames.FEEDBACK_ID and self.rx.last_reject is not None:
                self.invalid_streak += 1  # reported with the stale latch
                self.last_invalid = self.rx.last_reject
            self.rx.last_reject = None
            return None
        frame, result = got
        if isinstance(frame, frames.Feedback):
            tick = self._full_tick(frame, result)
            if tick is None or self._ahead_of_the_drive(tick, msg, result):
                return None
            self.last_valid_stamp = msg.timestamp or None
            if msg.timestamp:
                offset = msg.timestamp - tick * self.period_ns * 1e-9
                self.drive_origin = offset if self.drive_origin is None else min(
                    self.drive_origin, offset)
            self.invalid_streak = 0
            self.last_valid_ns = rx_ns
            self.tick = tick
            kernel_ns = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else rx_ns
            return Sample(tick, frame.position, frame.velocity, rx_ns, kernel_ns)
        if isinstance(frame, frames.Status):
            self._on_drive_status(frame)
        return None

    def _ahead_of_the_drive(self, tick: int, msg: can.Message, result: object) -> bool:
        """A FEEDBACK further ahead than the kernel timestamps allow is not the drive's:
        rejected (Ahead), taken back from the counter check, a named peer fault; the tick
        never jumps to it. Ahead: more than MAX_LEAD_PERIODS beyond the periods since the
        previous valid FEEDBACK and, in real time, beyond the drive's clock
        (`drive_origin`): a drive that sent the previous one late and catches up is behind
        its clock, never ahead of it (before, such a burst after a 30 ms stall was taken
        for a second sender). (Frames without a kernel timestamp are not bounded.)"""
        prev = self.last_valid_stamp
        if self.tick is None or prev is None or not msg.timestamp or tick <= self.tick + 1:
            return False
        periods = (msg.timestamp - prev) * 1e9 / self.period_ns
        if tick - self.tick <= periods + MAX_LEAD_PERIODS:
            return False
        if self.wall_clock_ticks and self.drive_origin is not None:
            clock = (msg.timestamp - self.drive_origin) * 1e9 / self.period_ns
            if tick <= clock + MAX_LEAD_PERIODS:
                return False  # behind the drive's clock: the drive catching up
        self.rx.alive.undo(result)  # type: ignore[arg-type]
        s = self.rx.stats
        s.accepted -= 1
        s.lost -= getattr(result, "lost", 0)
        s.skips -= 1 if getattr(result, "lost", 0) else 0
        what = (f"FEEDBACK tick {tick} is {tick - self.tick} ahead of {self.tick} "
                f"{periods:.1f} periods after it")
        self.rx.reject("Ahead", f"{what}: not the drive's")
        self.invalid_streak += 1
        self.last_invalid = "Ahead"
        self.peer_fault = (f"a FEEDBACK the drive could not have sent ({what}): a second "
                           "sender on the bus")
        return True

    def _resync_after_silence(self, rx_ns: int) -> None:
        """After RESYNC_PERIODS of silence in real time, FEEDBACK's distance is ambiguous:
        forget its counter and expect the tick the wall clock gives."""
        if (self.wall_clock_ticks and self.tick is not None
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
            log.info("controller: drive reports mode %s faults %s at its 8-bit frame tick %d",
                     frame.mode.name, frame.faults, frame.tick)
            self.drive_mode = frame.mode
        if frame.mode in (frames.Mode.SAFE_STOP, frames.Mode.FAULT):
            self.peer_fault = (f"the drive reports {frame.mode.name} (faults {frame.faults}) "
                               f"at the drive's 8-bit frame tick {frame.tick}")


class OwnSetup:
    """This project's frames: a fixed wire, no axis units to read, the node's options
    need nothing more."""

    wire = WIRE
    scaling = None

    def check(self, limits: HardLimits) -> None:
        """The wire was checked when the limits were made."""

    def drive(self, bus: can.BusABC, period_ns: int, wall_clock_ticks: bool) -> OwnDrive:
        return OwnDrive(bus, period_ns, wall_clock_ticks)


class OwnProfile:
    """`controller.drives.base.NodeProfile` of this project's frames."""

    name = PROFILE
    c_cycle = True
    #: The CiA 402 profile's options (argparse dest -> flag), refused here.
    OTHERS: ClassVar[dict[str, str]] = {"node_id": "--node-id", "eds": "--eds"}

    def refuse(self, options: Any) -> None:
        for dest, flag in self.OTHERS.items():
            if getattr(options, dest, None) is not None:
                raise ValueError(f"{flag} is for --drive cia402 (this run uses {PROFILE})")

    def setup(self, options: Any) -> OwnSetup:
        return OwnSetup()


NODE_PROFILE = OwnProfile()
