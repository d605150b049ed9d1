"""Lockstep is deterministic in outcome whatever the machine's speed: every wall-clock
supervision window of the master and the node widens to the lockstep timeout there,
and keeps its real-time length otherwise."""

from __future__ import annotations

import can
import pytest

from controller.bus.canopen.cia402 import AxisScaling
from controller.drives.canopen_setup import MAX_HEARTBEAT_MS, Cia402Settings
from controller.drives.cia402 import Cia402Master
from controller.fixed.registry import ControlSpec
from controller.node import NodeConfig
from controller.runtime.timing import LOCKSTEP_WINDOW_S

NODE = 5
SCALING = AxisScaling(1_000_000, 1000, 100.0, 1001)


def test_windows_widen_in_lockstep_only() -> None:
    real = Cia402Settings(NODE)
    lock = Cia402Settings(NODE, lockstep=True, lockstep_timeout_s=42.0)
    assert real.window(1.0) == 1.0 and lock.window(1.0) == 42.0
    assert real.drive_heartbeat_window_ms == 350 and lock.drive_heartbeat_window_ms == 42_000
    assert real.master_heartbeat_window_ms == 350 and lock.master_heartbeat_window_ms == 42_000
    assert Cia402Settings(NODE, lockstep=True).window(0.35) == LOCKSTEP_WINDOW_S
    assert LOCKSTEP_WINDOW_S * 1e3 <= MAX_HEARTBEAT_MS  # fits the drive's 0x1016


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), 65.6])
def test_a_lockstep_timeout_the_heartbeat_consumer_cannot_hold_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="lockstep timeout"):
        Cia402Settings(NODE, lockstep=True, lockstep_timeout_s=bad)


@pytest.mark.parametrize(("lockstep", "faults"), [(False, True), (True, False)])
def test_a_late_drive_heartbeat_faults_in_real_time_only(lockstep: bool, faults: bool) -> None:
    """1 s without the drive's heartbeat: a fault in real time (350 ms), nothing in lockstep
    (a slow machine, not a lost drive)."""
    with can.Bus(interface="virtual", channel="lockstep-windows") as bus:
        master = Cia402Master(bus, Cia402Settings(NODE, lockstep=lockstep), 1_000_000,
                             SCALING, od=object())
        master.last_heartbeat_ns = 0
        now = 1_000_000_000
        master.on_timer(now, None)  # type: ignore[arg-type]
        assert (master.take_peer_fault() is not None) is faults
        due = master.next_timer_ns(now, None)  # type: ignore[arg-type]
        if not faults:
            assert due == round(LOCKSTEP_WINDOW_S * 1e9)


def test_the_node_stale_window_is_the_lockstep_timeout_in_lockstep() -> None:
    spec = ControlSpec("ramp", "pid", 1000.0)
    assert NodeConfig(spec).stale_s == pytest.approx(0.01)
    assert NodeConfig(spec, wall_clock_ticks=False).stale_s == LOCKSTEP_WINDOW_S
    assert NodeConfig(spec, wall_clock_ticks=False, lockstep_timeout=7.0).stale_s == 7.0
    assert NodeConfig(spec, stale_timeout=3.0, wall_clock_ticks=False).stale_s == 3.0
