"""The friction-hil profile run by the firmware's frame layer in C (``--c-cycle``).

Every frame the node receives is one call of `fc_cycle` (firmware_ref/fc_cycle.h, through
`controller.fixed.c_cycle`): the C receiver validates it, an accepted FEEDBACK runs the C
cycle (limits, fc_step, the force limit, FORCE_CMD, telemetry pages, CTRL_STATUS), and
exactly the frames C returns go on the bus. The node (`controller.node`) keeps its part
unchanged, on the C's results: `CCycleLaw` hands it the force the C step computed, so the
node's record, fault events and exit code are those of a Python run, and its own checks
(limits, fault latch, mode) run beside the C's as a cross-check: the node commanding other
than what C sent, or latching other than C, ends the run (`CycleMismatch`), zero force.

Time in lockstep: the C counts periods in calls and the drive waits for every answer, so
there is no period clock; the C's own stale check is off and the node's window of silence
latches it (`CCycle.latch`), as the wall-clock checks of the node do (the bus failing).
While latched, an empty period every period_ns gives the C's CTRL_STATUS heartbeat. The
task's room at the first FEEDBACK (`NodeConfig.extent`) is checked here before C takes the
frame, so a start outside the window latches before C steps: CTRL_STATUS then comes
before the zero FORCE_CMD (the Python node sends it after).
"""

from __future__ import annotations

import logging
import time
from typing import Protocol

import can

from controller.bus.own import frames
from controller.bus.rejects import RxStats
from controller.drives.base import NodeState, Sample
from controller.drives.own import PROFILE, WIRE, OwnDrive
from controller.fixed.c_cycle import (
    FC_CAN_ERROR,
    FC_CAN_EXTENDED,
    FC_CAN_FD,
    FC_CAN_REMOTE,
    NO_STALE_PERIODS,
    VERDICTS,
    CCycle,
    CCycleLib,
    CFrame,
    limit_words,
)
from controller.fixed.qformat import FF, FX
from controller.fixed.registry import ControlSpec, build_controller
from controller.runtime.timing import ClockMap, now_ns

log = logging.getLogger("controller")
LOG_LIMIT = 20  # rejections logged per reason (then counted only)
_NAMES = {frames.FORCE_CMD_ID: "FORCE_CMD", frames.CTRL_STATUS_ID: "CTRL_STATUS",
          frames.TELEMETRY_ID: "CTRL_TELEMETRY"}


class HardLimits(Protocol):
    """The node's hard limits (`controller.node.Limits`): N, m, m, m/s."""

    force: float
    x_min: float
    x_max: float
    v_max: float


class CycleMismatch(RuntimeError):
    """The node's checks and the C cycle disagree (a bug in one of them)."""


def to_c(msg: can.Message) -> CFrame:
    """A python-can message as the C receiver gets it (first 8 data bytes)."""
    f = CFrame()
    f.id = msg.arbitration_id
    f.dlc = msg.dlc & 0xFF
    data = bytes(msg.data or b"")
    f.len = min(len(data), 8)
    f.flags = ((FC_CAN_EXTENDED if msg.is_extended_id else 0)
               | (FC_CAN_REMOTE if msg.is_remote_frame else 0)
               | (FC_CAN_ERROR if msg.is_error_frame else 0)
               | (FC_CAN_FD if msg.is_fd else 0))
    for i, b in enumerate(data[:8]):
        f.data[i] = b
    return f


def frame_bytes(f: CFrame) -> tuple[int, bytes]:
    """(ID, data) of a C frame."""
    return f.id, bytes(f.data[: f.len])


class CCycleDrive:
    """The friction-hil frames, made and checked by fc_cycle (one call per frame)."""

    profile = PROFILE
    wire = WIRE
    feedback_name = "FEEDBACK"
    rearm_hint = OwnDrive.rearm_hint
    session_over = False

    def __init__(self, bus: can.BusABC, spec: ControlSpec, period_ns: int, limits: HardLimits,
                 relative_start: bool = False,
                 extent: tuple[float, float] | None = None,
                 lib: CCycleLib | None = None) -> None:
        if spec.arith != "fixed" or spec.controller != "adaptive":
            raise ValueError("the C cycle runs the firmware step: --controller adaptive "
                             "--arith fixed")
        self.bus, self.spec, self.period_ns = bus, spec, period_ns
        self.lib = lib if lib is not None else CCycleLib()
        self.limits = lim = limits
        self.words = limit_words(lim.x_min, lim.x_max, lim.v_max, lim.force, NO_STALE_PERIODS)
        self.relative_start, self.extent = relative_start, extent
        self.reference = spec.reference()
        self.fixed = build_controller(spec).fixed  # type: ignore[attr-defined]
        self.origin_word: int | None = None if relative_start else 0
        self.cycle = CCycle(self.lib, self.fixed, self.words, self._ref_words)
        self.clock = ClockMap()
        self.pending: list[CFrame] = []  # the cycle's frames after its FORCE_CMD
        self.command_frame: CFrame | None = None
        self.stepped_tick: int | None = None  # the tick fc_step ran for, this frame
        self._tx = {"FORCE_CMD": 0, "CTRL_STATUS": 0, "CTRL_TELEMETRY": 0}
        self.tx_errors = 0
        self.peer_fault: str | None = None
        self.invalid_streak = 0
        self.last_invalid: str | None = None
        self.next_period_ns: int | None = None
        self.logged: dict[str, int] = {}
        self._stats = RxStats()  # the C's counters (the node adds RecvError to it)

    # ---------------------------------------------------------------- the C's inputs

    def _ref_words(self, tick: int) -> tuple[int, int, int]:
        """The nominal reference of tick (the step adds its p.e.), the task's origin
        folded into xd: fc_step sees xd + o - x, the Python step xd - (x - o), the same
        words (x and o are wire words)."""
        nom = self.reference.nominal(tick * self.spec.dt)
        return (FX.to_raw(nom.xd) + (self.origin_word or 0), FX.to_raw(nom.vd),
                FX.to_raw(nom.ad))

    def _first_feedback(self, msg: can.Message) -> None:
        """Before C takes the first valid FEEDBACK: the task's origin, and its room."""
        if msg.arbitration_id != frames.FEEDBACK_ID or self.cycle.tick is not None:
            return
        try:
            fb = frames.decode_can(msg)
        except frames.FrameError:
            return  # rejected by C as well (the same checks, tests/firmware_ref)
        assert isinstance(fb, frames.Feedback)
        x = fb.position
        if self.origin_word is None:
            self.origin_word = FX.to_raw(x)
        lim = self.limits
        origin = x if self.relative_start else 0.0
        if self.extent is None or not lim.x_min <= x <= lim.x_max or abs(fb.velocity) > \
                lim.v_max:
            return  # C latches those limits itself
        lo, hi = origin + self.extent[0], origin + self.extent[1]
        if lo < lim.x_min or hi > lim.x_max:
            self._send_all(self.cycle.latch(frames.Fault.LIMIT_POSITION.value))

    # ---------------------------------------------------------------- sending

    def _send(self, f: CFrame) -> None:
        fid, data = frame_bytes(f)
        name = _NAMES.get(fid, f"0x{fid:03X}")
        try:
            self.bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        except (can.CanError, OSError) as exc:
            self.tx_errors += 1
            if self.tx_errors <= 20:
                log.warning("controller: cannot send %s: %s", name, exc)
            return
        self._tx[name] = self._tx.get(name, 0) + 1

    def _send_all(self, sent: list[CFrame]) -> None:
        for f in sent:
            self._send(f)

    # ---------------------------------------------------------------- the Drive protocol

    @property
    def stats(self) -> RxStats:
        r, s = self.cycle.rx, self._stats
        s.received, s.accepted, s.ignored_own, s.lost, s.skips = (
            r.received, r.accepted, r.ignored_own, r.lost, r.skips)
        for i, n in enumerate(r.rejected):
            reason = VERDICTS[i]
            if n and reason not in (None, "own"):
                s.rejected[reason] = n  # type: ignore[index]
        return s

    @property
    def tx(self) -> dict[str, int]:
        return {**self._tx, "errors": self.tx_errors} if self.tx_errors else dict(self._tx)

    def warm_up(self) -> None:
        scratch = CCycle(self.lib, self.fixed, self.words, self._ref_words)
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, 0))
        scratch.period([to_c(can.Message(arbitration_id=fb.arbitration_id, data=fb.data,
                                          is_extended_id=False))])
        scratch.leave()
        self.clock.to_mono_ns(time.time())

    def open(self) -> Sample | None:
        log.info("controller: every frame goes through fc_cycle (%s)", self.lib.step.path)
        return None  # the drive runs by itself; its first FEEDBACK starts the loop

    def on_frame(self, msg: can.Message, rx_ns: int) -> Sample | None:
        c = self.cycle.c
        accepted, rejected = c.rx.accepted, list(c.rx.rejected)
        latched = c.latched
        self._first_feedback(msg)
        sent = self.cycle.period([to_c(msg)])
        self.next_period_ns = rx_ns + self.period_ns
        self.stepped_tick = None
        if c.rx.accepted == accepted:  # rejected or ignored: nothing sent
            self._rejected(msg, rejected)
            self._send_all(sent)
            return None
        if msg.arbitration_id != frames.FEEDBACK_ID:  # DRIVE_STATUS
            if c.latched and not latched:  # the drive stopped or faulted: C latched
                st = frames.decode_can(msg)
                assert isinstance(st, frames.Status)
                self.peer_fault = (f"the drive reports {st.mode.name} (faults {st.faults}) "
                                   f"at the drive's 8-bit frame tick {st.tick}")
            self._send_all(sent)
            return None
        fb = frames.decode_can(msg)
        assert isinstance(fb, frames.Feedback)
        if not sent or sent[0].id != frames.FORCE_CMD_ID:
            raise CycleMismatch(f"fc_cycle answered FEEDBACK tick {c.tick} without a "
                                "FORCE_CMD first")
        self.command_frame, self.pending = sent[0], sent[1:]
        if not latched and c.latched in (0, frames.Fault.LIMIT_FORCE.value):
            self.stepped_tick = c.tick  # fc_step ran (the force limit latches after it)
        self.invalid_streak = 0
        kernel_ns = self.clock.to_mono_ns(msg.timestamp) if msg.timestamp else rx_ns
        return Sample(c.tick, fb.position, fb.velocity, rx_ns, kernel_ns)

    def _rejected(self, msg: can.Message, before: list[int]) -> None:
        """One line per rejected frame (LOG_LIMIT per reason), the reason C gave."""
        now = list(self.cycle.c.rx.rejected)
        reason = next((VERDICTS[i] for i, (a, b) in enumerate(zip(before, now, strict=True))
                       if b > a), None)
        if reason is None:
            return  # an own ID (ignored)
        if msg.arbitration_id == frames.FEEDBACK_ID:
            self.invalid_streak += 1
            self.last_invalid = reason
        seen = self.logged[reason] = self.logged.get(reason, 0) + 1
        if seen <= LOG_LIMIT:
            log.warning("controller: fc_cycle rejected frame 0x%03X (DLC %d) [%s]",
                        msg.arbitration_id, msg.dlc, reason)

    def take_peer_fault(self) -> str | None:
        fault, self.peer_fault = self.peer_fault, None
        return fault

    def command(self, tick: int, force: float) -> None:
        """Send the FORCE_CMD C made for this tick: the node's force must be the same."""
        f, self.command_frame = self.command_frame, None
        if f is None:
            raise CycleMismatch(f"the node commands tick {tick} but fc_cycle made no "
                                "FORCE_CMD")
        cmd = frames.decode(f.id, bytes(f.data[: f.len]))
        assert isinstance(cmd, frames.ForceCommand)
        if cmd.tick != tick % 256 or cmd.force != force:
            raise CycleMismatch(f"tick {tick}: the node commands {force!r} N, fc_cycle "
                                f"sent {cmd.force!r} N for its tick {cmd.tick}")
        self._send(f)

    def after_cycle(self, tick: int, node: NodeState, latched_now: bool) -> None:
        """The rest of C's frames of this period; the node's latch and mode are C's."""
        pending, self.pending = self.pending, []
        self._check_state(node, f"tick {tick}")
        self._send_all(pending)

    def _check_state(self, node: NodeState, where: str) -> None:
        c = self.cycle.c
        if node.latched.value != c.latched or int(node.mode) != c.mode:
            raise CycleMismatch(f"{where}: the node is {node.mode.name} latched "
                                f"{node.latched!r}, fc_cycle mode {c.mode} latched "
                                f"{frames.Fault(c.latched)!r}")

    def on_fault(self, node: NodeState, tick: int, immediate: bool) -> None:
        """A fault the node found (its window of silence, the bus failing) latches C,
        which reports it; one C found is C's already."""
        if not self.cycle.c.latched:
            self._send_all(self.cycle.latch(node.latched.value))
        if self.cycle.c.latched != node.latched.value:
            raise CycleMismatch(f"tick {tick}: the node latched {node.latched!r}, fc_cycle "
                                f"{frames.Fault(self.cycle.c.latched)!r}")
        self.next_period_ns = now_ns() + self.period_ns

    def next_timer_ns(self, now: int, node: NodeState) -> int | None:
        return self.next_period_ns if self.cycle.c.latched else None

    def on_timer(self, now: int, node: NodeState) -> None:
        """Latched: an empty period each period_ns without frames (C's heartbeat)."""
        nxt = self.next_period_ns
        if self.cycle.c.latched and nxt is not None and now >= nxt:
            self._send_all(self.cycle.period([]))
            self.next_period_ns = now + self.period_ns

    def rearm(self) -> bool:
        self.cycle.rearm()
        self.invalid_streak = 0
        self.peer_fault = None
        self.next_period_ns = None
        return True

    def close(self, node: NodeState) -> None:
        """fc_cycle_leave: zero force for the next tick and CTRL_STATUS SAFE_STOP."""
        errors = self.tx_errors
        sent = self.cycle.leave()
        self._send_all(sent)
        if self.tx_errors > errors:
            log.error("controller: could not send the final zero force")
            return
        cmd = frames.decode(sent[0].id, bytes(sent[0].data))
        assert isinstance(cmd, frames.ForceCommand)
        log.info("controller: fc_cycle sent zero force for tick %d (8-bit) and SAFE_STOP "
                 "before exiting", cmd.tick)

    def invalid_note(self) -> str:
        if not self.invalid_streak:
            return ""
        return (f", {self.invalid_streak} invalid FEEDBACK frames rejected meanwhile "
                f"(last: {self.last_invalid})")

    def summary(self) -> None:
        return None  # the frames' counts are the node's own (rx, tx)


class CCycleLaw:
    """The node's law on the C cycle's results: the force fc_step computed for the tick
    (the node records it and checks its limit), the reference the node records as the
    Python law does, the step's telemetry from the C's words."""

    def __init__(self, spec: ControlSpec, drive: CCycleDrive) -> None:
        self.spec, self.dt, self.drive = spec, spec.dt, drive
        self.reference = drive.reference
        self.controller = drive.cycle  # telemetry()
        self.telemetry_keys = list(drive.cycle.telemetry())

    def reset(self) -> None:
        """The C step starts afresh with the drive's re-arm (fc_cycle_rearm)."""

    def step(self, tick: int, x: float, v: float) -> tuple[float, float, float, float]:
        """(u, xd, vd, xd_nom) of tick `tick`: u is fc_step's, computed in this frame's
        fc_cycle call (x, v were the C's inputs, from the frame)."""
        if self.drive.stepped_tick != tick:
            raise CycleMismatch(f"the node steps tick {tick}, fc_cycle stepped "
                                f"{self.drive.stepped_tick}")
        t = tick * self.dt
        ref = self.reference.sample(t)
        return (FF.to_float(self.drive.cycle.out.force), ref.xd, ref.vd,
                self.reference.nominal(t).xd)
