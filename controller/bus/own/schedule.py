"""The frame schedule of the HIL loop, read from the DBC: which frame goes out in which
control tick.

GenMsgCycleTime and GenMsgStartDelayTime are counted in ticks relative to FEEDBACK's cycle
time (one frame per tick): a frame with period P and phase D goes out in every tick k
with k % P == D. The pages of the multiplexed CTRL_TELEMETRY go out in consecutive ticks
from its phase, one page per tick (at 1 kHz: DRIVE_STATUS at 0, telemetry pages at 1..4,
CTRL_STATUS at 5 of every 10 ticks, so no tick carries two of them).
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.bus.own.dbc import DB
from controller.bus.own.frames import TelemetryItem


@dataclass(frozen=True)
class PeriodicFrame:
    """A frame sent in every cycle k with k % period == phase."""

    name: str
    dlc: int = 8
    period: int = 1  # control cycles
    phase: int = 0
    extended: bool = False

    def __post_init__(self) -> None:
        if self.period < 1 or not 0 <= self.phase < self.period:
            raise ValueError(f"{self.name}: need period >= 1 and 0 <= phase < period")

    def due(self, tick: int) -> bool:
        return tick % self.period == self.phase


def _attribute(message_name: str, name: str) -> int:
    attrs = DB.get_message_by_name(message_name).dbc.attributes  # type: ignore[union-attr]
    if name in attrs:
        return int(attrs[name].value)
    return int(DB.dbc.attribute_definitions[name].default_value)  # type: ignore[union-attr]


def hil_schedule() -> tuple[PeriodicFrame, ...]:
    """Every frame of the matrix with its period and phase in ticks (telemetry per page)."""
    base = DB.get_message_by_name("FEEDBACK").cycle_time or 1
    frames: list[PeriodicFrame] = []
    for m in DB.messages:
        period = (m.cycle_time or base) // base
        phase = _attribute(m.name, "GenMsgStartDelayTime") // base
        if m.is_multiplexed():
            frames += [PeriodicFrame(f"{m.name}[{item.name}]", m.length, period,
                                     (phase + item.value) % period) for item in TelemetryItem]
        else:
            frames.append(PeriodicFrame(m.name, m.length, period, phase % period))
    return tuple(frames)


#: The schedule by frame name (telemetry pages as ``CTRL_TELEMETRY[B_HAT]`` etc.).
SCHEDULE: dict[str, PeriodicFrame] = {f.name: f for f in hil_schedule()}
#: Ticks between two telemetry snapshots (the snapshot is latched at phase 0).
TELEMETRY_PERIOD = SCHEDULE["CTRL_TELEMETRY[B_HAT]"].period
#: Ticks between two status frames of a node (also the heartbeat of a faulted one).
STATUS_PERIOD = SCHEDULE["CTRL_STATUS"].period


def due(name: str, tick: int) -> bool:
    """Whether frame `name` of the schedule goes out in control tick `tick`."""
    return SCHEDULE[name].due(tick)

#: The highest loop rate the nodes accept. The schedule's mean load is 351 bits per cycle
#: with worst-case stuffing (`controller.bus.busload`): 70 % of a 1 Mbit/s bus at 2 kHz,
#: all of it at 2.85 kHz; and the Python loops turn a cycle around in ~0.25 ms (p99) on
#: this class of machine, half a period at 2 kHz.
MAX_LOOP_RATE_HZ = 2000.0
