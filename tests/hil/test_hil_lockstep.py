"""Lockstep HIL: the drive advances only when the command of the current tick has come,
so the run is deterministic and must equal the offline bench with the CAN wire model
(`WireModel.can()`: x, v quantised as FEEDBACK carries them, u as FORCE_CMD) in every
float of every column, for every float controller; invalid frames injected into the
loop are rejected and counted by their receiver and change nothing."""

from __future__ import annotations

import pytest
from hil_helpers import REPORT, differing_columns, missing_from_log, read_log, scenario

from controller.bench.fault_injector import LIVE_FAULTS, read_sent
from controller.bench.hil import run_hil
from controller.bench.hil_results import offline_replay
from controller.bench.profiles import HilConfig
from controller.bus.own import frames
from controller.law.registry import CONTROLLERS
from controller.node import Limits

# In the vcan0 guest too (marked vcan): one lockstep run with injected frames on SocketCAN
# (raw sockets, the frame log); fixed point vs float is not about the bus: native only.

#: The float reference controller (the adaptive compensator; static until it is registered).
FLOAT = "adaptive" if "adaptive" in CONTROLLERS else "static"
WIDE = Limits(force=1e3, x_min=-3.9, x_max=3.9, v_max=3.9)  # equality, not supervision
COUNT = 10  # injections per class of invalid frames, from a third process


@pytest.fixture(scope="module")
def run(hil_env, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("lockstep")
    s = scenario("--task", "step", "--controller", FLOAT, "--duration", "1.5", "--rate",
                 "1000", "--pe", "0.02@5", "--set", "controller.theta0_scale=1.5")
    cfg = HilConfig(s, "lockstep", hil_env.transport, limits=WIDE, plot=False,
                    inject=LIVE_FAULTS, inject_count=COUNT)
    return {"res": run_hil(cfg, out), "scenario": s, "out": out}


@pytest.mark.vcan
def test_lockstep_trace_equals_offline_wire_bench_bit_for_bit(run) -> None:
    res, s = run["res"], run["scenario"]
    offline = offline_replay(s)
    assert res.summary.n_steps == s.n_steps == len(offline["t"])
    assert res.summary.deadline_misses == 0, res.summary.late_ticks
    assert set(offline.names) <= set(res.trace.names)
    assert differing_columns(res.trace, offline) == {}
    REPORT.append(f"lockstep {FLOAT}: {s.n_steps} ticks bit-exact with invalid frames "
                  f"injected, 0 misses, wall {res.summary.run.wall_time_s:.1f} s")


@pytest.mark.vcan
def test_injected_invalid_frames_are_rejected_counted_and_logged(run) -> None:
    res, out = run["res"], run["out"]
    sent = read_sent(out / "injected.csv")
    assert len(sent) == COUNT * (len(LIVE_FAULTS) - 1 + 8)
    foreign = COUNT + 8 * COUNT  # "unknown" + "flood" reach both nodes
    drive = res.summary.frames.drive
    ctrl = res.summary.frames.controller
    assert drive is not None and ctrl is not None
    assert drive.rejected == {"BadCrc": COUNT, "WrongDlc": COUNT, "OutOfRange": COUNT,
                                 "ReservedBits": COUNT, "UnknownId": foreign}
    assert ctrl.rejected == {"BadCrc": COUNT, "WrongDlc": COUNT, "OutOfRange": COUNT,
                                "UnknownId": foreign}
    assert drive.lost == ctrl.lost == 0
    assert 77.0 not in set(res.drive["u_applied"])  # the bogus force never applied
    drive_log = (out / "drive.log").read_text()
    ctrl_log = (out / "controller.log").read_text()
    for reason in ("BadCrc", "WrongDlc", "OutOfRange", "ReservedBits", "UnknownId"):
        assert f"[{reason}]" in drive_log
    assert "rejected FORCE_CMD (0x011): CRC byte" in drive_log
    assert "rejected FEEDBACK (0x010): CRC byte" in ctrl_log


@pytest.mark.vcan
def test_frame_log_holds_every_frame_sent(run) -> None:
    res, out = run["res"], run["out"]
    logged = read_log(out / "frames.blf")
    tx = {**res.summary.frames.drive_tx, **res.summary.frames.controller_tx}
    sent = read_sent(out / "injected.csv")
    assert len(logged) == sum(tx.values()) + len(sent) == res.summary.frames.logged
    assert not missing_from_log(sent, logged)


@pytest.mark.vcan
def test_lockstep_status_frames_carry_no_wall_clock_flags(run) -> None:
    """Lockstep has no deadlines: however slow the machine, no CTRL_STATUS on the wire
    says DEADLINE_MISS or CMD_STALE (they once did in about a seventh of the frames)."""
    injected = {bytes(m.data) for m in read_sent(run["out"] / "injected.csv")
                if m.arbitration_id == frames.CTRL_STATUS_ID}
    status = [frames.decode(m.arbitration_id, bytes(m.data))
              for m in read_log(run["out"] / "frames.blf")
              if m.arbitration_id == frames.CTRL_STATUS_ID and bytes(m.data) not in injected]
    assert len(status) >= run["scenario"].n_steps // 10
    wall = frames.Fault.DEADLINE_MISS | frames.Fault.CMD_STALE
    flagged = [st.tick for st in status if st.faults & wall]
    assert flagged == [], f"{len(flagged)} of {len(status)} CTRL_STATUS flagged"
    assert run["res"].summary.faults.controller == []


def test_lockstep_fixed_point_controller_is_bit_identical(hil_env, tmp_path) -> None:
    """The firmware's fixed-point step (`--arith fixed`, p.e. generated inside the step)
    over the bus gives the offline bench's trace bit for bit."""
    s = scenario("--task", "sine", "--controller", "adaptive", "--arith", "fixed",
                 "--duration", "0.5", "--rate", "1000", "--pe", "0.01@2")
    res = run_hil(HilConfig(s, "lockstep", hil_env.transport, limits=WIDE, plot=False),
                  tmp_path)
    offline = offline_replay(s)
    assert res.summary.deadline_misses == 0
    assert differing_columns(res.trace, offline) == {}
    REPORT.append(f"lockstep adaptive fixed-point: {s.n_steps} ticks bit-exact")
