"""The seam between the controller node and a drive: what the node needs from any drive
profile, in SI units.

A profile (`controller.drives.own` for this project's DBC frames, `controller.drives.cia402`
for CANopen CiA 402 cyclic synchronous torque) turns the frames of its bus into one
`Sample` per control cycle (the drive's tick, position, velocity) and a force into the
cycle's command; it reports what the drive says about itself as a peer fault, and it
knows how to bring the drive up (`open`) and leave it safe (`close`: zero force first).
The node (`controller.node`) owns the law, the limits, the fault latch and the records.

`PROFILES` names the module of each profile; its ``NODE_PROFILE`` (a `NodeProfile`)
sets the profile up from the node's options (``python -m controller run``), so the
command line holds no branch on the profile. A new profile is one module here with a
`Drive` and a ``NODE_PROFILE``, and one line in `PROFILES`.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Any, Protocol

import can

from controller.bus.own import frames
from controller.bus.rejects import RxStats


class DriveError(RuntimeError):
    """The drive could not be brought up (the run cannot start): the message says which
    step failed and what the drive answered."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One cycle's feedback: the drive's tick, position [m] and velocity [m/s] as the
    wire carried them, when the node got it (`now_ns`) and when the kernel received its
    last frame (mapped to the same clock)."""

    tick: int
    x: float
    v: float
    rx_ns: int
    kernel_ns: int


@dataclass(frozen=True)
class WireRange:
    """What a profile's frames can carry: |x| and |v| below these [m, m/s], |force| up to
    `force` [N] (the command saturates there). `source` names the fields, for errors."""

    x: float
    v: float
    force: float
    source: str


class NodeState(Protocol):
    """What a profile may read of the node (for status and telemetry frames)."""

    mode: frames.Mode
    latched: frames.Fault

    def take_flags(self) -> frames.Fault: ...
    def telemetry(self) -> dict[str, float]: ...


class Drive(Protocol):
    """A drive profile on one bus."""

    profile: str
    wire: WireRange
    feedback_name: str  # what the feedback is called in messages ("FEEDBACK", "TPDO1+2")
    session_over: bool  # the profile ended the session (e.g. CiA 402 after a fault)
    rearm_hint: str  # what follows a latched fault, for its log line

    @property
    def stats(self) -> RxStats: ...
    @property
    def tx(self) -> dict[str, int]: ...

    def warm_up(self) -> None:
        """Run every per-cycle path once off the bus (so cycle 0 is not slower)."""

    def open(self) -> Sample | None:
        """Bring the drive up (configure, enable); may return the first cycle's sample.
        Raises `DriveError` when the drive refuses."""

    def on_frame(self, msg: can.Message, rx_ns: int) -> Sample | None:
        """Take one received frame; a complete, valid feedback gives a `Sample`."""

    def take_peer_fault(self) -> str | None:
        """Why the drive is no longer applying commands (its own fault or stop), once."""

    def command(self, tick: int, force: float) -> None:
        """Send the force [N] answering `tick` (saturated to the wire's range)."""

    def after_cycle(self, tick: int, node: NodeState, latched_now: bool) -> None:
        """Whatever else goes out in this cycle (status, telemetry, the next SYNC)."""

    def next_timer_ns(self, now_ns: int, node: NodeState) -> int | None:
        """When `on_timer` wants to run next (None: no timer)."""

    def on_timer(self, now_ns: int, node: NodeState) -> None:
        """Periodic work between frames (a faulted node's status heartbeat, ...)."""

    def on_fault(self, node: NodeState, tick: int, immediate: bool) -> None:
        """The node latched a fault at `tick`: zero force is commanded from now on.
        `immediate`: the fault came between cycles (report it now, not after a command)."""

    def rearm(self) -> bool:
        """Prepare to run again after a latched fault; False if the profile cannot."""

    def close(self, node: NodeState) -> None:
        """Leave the drive safe: zero force first, then whatever the profile's shutdown
        is. Never raises for a failed bus (it logs)."""

    def invalid_note(self) -> str:
        """Rejected feedback since the last valid one, for the stale fault's message."""

    def summary(self) -> object | None:
        """The profile's own part of controller.json (``drive``; a JSON-ready dataclass),
        None if it has none."""


def check_limits(force: float, x_min: float, x_max: float, v_max: float,
                 wire: WireRange) -> None:
    """Every limit must lie inside what the wire carries: a limit at or beyond it could
    never trip, since the senders saturate (ValueError naming the limit)."""
    checks = (("force limit", force, 0.0, wire.force, "N"),
              ("x_max", x_max, -wire.x, wire.x, "m"),
              ("x_min", x_min, -wire.x, wire.x, "m"),
              ("v_max", v_max, 0.0, wire.v, "m/s"))
    for name, value, lo, hi, unit in checks:
        if not (math.isfinite(value) and lo < value < hi):
            raise ValueError(f"{name} {value!r} {unit} must be finite and inside "
                             f"({lo:g}, {hi:g}) {unit}, the range {wire.source} carries "
                             "(a limit at or beyond it can never trip)")


class HardLimits(Protocol):
    """What a profile's set-up needs of the node's limits."""

    force: float

    def check(self, wire: WireRange) -> None: ...


class DriveSetup(Protocol):
    """A profile configured from the node's options, before the bus is open."""

    wire: WireRange  # what the limits are checked against before the drive is known
    scaling: Any  # the axis units an identification is given (None: fixed by the wire)

    def check(self, limits: HardLimits) -> None:
        """The limits against what the drive carries (ValueError naming the limit)."""

    def drive(self, bus: can.BusABC, period_ns: int, wall_clock_ticks: bool) -> Drive:
        """The profile's drive on `bus`."""


class NodeProfile(Protocol):
    """How the controller node's command line sets one profile up."""

    name: str
    c_cycle: bool  # the firmware's C frame layer speaks this profile

    def refuse(self, options: Any) -> None:
        """ValueError naming an option (argparse dest) given that is another profile's."""

    def setup(self, options: Any) -> DriveSetup:
        """The profile from the node's options (ValueError for bad ones)."""


#: Drive profile -> the module holding its `Drive` and ``NODE_PROFILE`` (imported on use:
#: the CiA 402 profile loads canopen).
PROFILES = {"friction-hil": "controller.drives.own", "cia402": "controller.drives.cia402"}
DEFAULT_PROFILE = "friction-hil"
#: Other names a command line takes for a profile.
ALIASES = {"own": "friction-hil"}


def node_profile(name: str) -> NodeProfile:
    """The profile called `name` (KeyError if none is)."""
    return importlib.import_module(PROFILES[name]).NODE_PROFILE
