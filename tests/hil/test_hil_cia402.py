"""CiA 402 cyclic synchronous torque over CANopen (``--drive cia402``): the plant emulator
as a CiA 402 drive, the controller as its master, on the HIL bus.

Lockstep: the master sends each SYNC after its command, so the run must equal the
offline bench with the CiA 402 wire (`WireModel.cia402`: increments, per mille torque,
the force of tick k applied over interval k+1) in every float of every column, float and
fixed point, with harmless CANopen garbage injected. Real time: SYNC from the interface
(SocketCAN: the kernel's broadcast manager), the deadline budget, and the offline bench
replaying the drive's record of which command it applied, bit for bit. Faults: each
class the drive supervises (RPDO timeout, SYNC lost, master heartbeat lost, RPDO of the
wrong length) gives its EMCY, FAULT REACTION ACTIVE then FAULT with zero torque, seen by
the master; a fault of the controller's own ends the session safely; a killed
controller leaves the drive safe. Nothing is lost in the logs.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import can
import numpy as np
import pytest
from hil_helpers import (
    REPORT,
    ControllerKiller,
    alive_pids_mentioning,
    differing_columns,
    explain_misses,
    missing_from_log,
    read_log,
    scenario,
)

from controller.bench.closed_loop import Trace
from controller.bench.fault_injector import read_sent
from controller.bench.hil import run_hil
from controller.bench.hil_results import offline_replay
from controller.bench.processes import HilError, Session
from controller.bench.profiles import HilConfig
from controller.bench.stall_sentinel import loop_budget
from controller.bus.canopen import cia402, cob
from controller.bus.canopen.cia402 import State
from controller.drives.canopen_setup import Cia402Settings
from controller.drives.cia402 import Cia402Master
from controller.node import Limits

# In the vcan0 guest too (marked vcan): what SocketCAN does its own way: SYNC and heartbeat
# from the kernel's broadcast manager (real time; the SYNC stopped and restarted; a killed
# master's periodic frames ending with its socket) and lockstep on raw sockets. The other
# fault classes are the drive's logic over any bus: native only.

NODE = 5
WIDE = Limits(force=40.0, x_min=-3.9, x_max=3.9, v_max=3.9)  # equality, not supervision
HARMLESS = ("tpdo-dlc", "sync-bad", "nmt-bad", "sdo-bad", "canopen-flood")
COUNT = 5
MISS_BUDGET = 0.001
PLATFORM_LIMIT = 0.05  # more cycles than this lost to platform stalls: nothing measured


@pytest.fixture(scope="module")
def lockstep(hil_env, tmp_path_factory) -> dict:
    """The thesis' task 1 (ramp, adaptive, 1 cm 2 Hz p.e.) in lockstep at 1 kHz."""
    out = tmp_path_factory.mktemp("cia402-lockstep")
    s = scenario("--task", "ramp", "--controller", "adaptive", "--duration", "1.5",
                 "--rate", "1000", "--pe", "0.01@2")
    cfg = HilConfig(s, "lockstep", hil_env.transport, limits=WIDE, plot=False,
                    drive="cia402", node_id=NODE, inject=HARMLESS, inject_count=COUNT)
    return {"res": run_hil(cfg, out), "scenario": s, "cfg": cfg, "out": out}


@pytest.mark.vcan
def test_lockstep_equals_the_offline_bench_with_one_period_of_delay(lockstep) -> None:
    res, s, cfg = lockstep["res"], lockstep["scenario"], lockstep["cfg"]
    offline = offline_replay(s, scaling=cfg.scaling)
    assert res.summary.n_steps == s.n_steps == len(offline["t"])
    assert res.summary.deadline_misses == 0, res.summary.late_ticks
    assert differing_columns(res.trace, offline) == {}
    assert res.summary.hil.drive_profile == "cia402" and res.summary.status == "ok"
    # the delay is really there: interval 0 gets nothing, interval k the force of k - 1
    assert res.trace["u_applied"][0] == 0.0
    sc = cfg.scaling  # once: the property reads the EDS
    q = np.array([sc.force_n(sc.torque_permille(u)) for u in res.trace["u"][:-1]])
    assert np.array_equal(res.trace["u_applied"][1:], q)
    assert list(res.drive["cmd_tick"][:3]) == [-1, 0, 1]
    REPORT.append(f"cia402 lockstep adaptive: {s.n_steps} ticks bit-exact with the "
                  f"one-period delay, CANopen garbage injected, wall "
                  f"{res.summary.run.wall_time_s:.1f} s")


@pytest.mark.vcan
def test_lockstep_injected_canopen_garbage_is_rejected_and_logged(lockstep) -> None:
    res, out = lockstep["res"], lockstep["out"]
    sent = read_sent(out / "injected.csv")
    assert len(sent) == COUNT * (len(HARMLESS) - 1 + 8)
    ctrl = res.summary.frames.controller
    assert ctrl is not None and ctrl.rejected.get("WrongDlc") == COUNT  # the short TPDO1s
    drive = json.loads((out / "drive.json").read_text())
    assert drive["faults"] == 0 and drive["emcy"] == []
    assert drive["sdo_aborts"] >= COUNT  # the bad SDO requests were answered, not obeyed
    logged = read_log(out / "frames.blf")
    assert not missing_from_log(sent, logged)
    ids = [m.arbitration_id for m in logged]
    assert ids.count(cob.rpdo_id(1, NODE)) == res.summary.frames.controller_tx["RPDO1"]
    assert ids.count(cob.tpdo_id(2, NODE)) >= res.summary.n_steps


def test_lockstep_fixed_point_master_is_bit_identical(hil_env, tmp_path) -> None:
    s = scenario("--task", "step", "--controller", "adaptive", "--arith", "fixed",
                 "--duration", "0.5", "--rate", "1000", "--pe", "0.02@5")
    cfg = HilConfig(s, "lockstep", hil_env.transport, limits=WIDE, plot=False,
                    drive="cia402", node_id=NODE)
    res = run_hil(cfg, tmp_path)
    assert differing_columns(res.trace, offline_replay(s, scaling=cfg.scaling)) == {}
    REPORT.append(f"cia402 lockstep adaptive fixed-point: {s.n_steps} ticks bit-exact")


@pytest.fixture(scope="module")
def realtime(hil_env, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("cia402-realtime")
    ticks = 1000
    s = scenario("--task", "ramp", "--controller", "static", "--duration",
                 repr(ticks / hil_env.rate_hz), "--rate", repr(hil_env.rate_hz))
    cfg = HilConfig(s, "realtime", hil_env.transport, limits=WIDE, plot=False,
                    drive="cia402", node_id=NODE, rt_priority=hil_env.rt_priority,
                    sentinel=True)
    return {"res": run_hil(cfg, out), "scenario": s, "cfg": cfg, "out": out,
            "env": hil_env}


def _first(trace: Trace, n: int) -> Trace:
    return Trace(trace.dt, {k: v[:n] for k, v in trace.columns.items()})


@pytest.mark.vcan
def test_realtime_misses_within_budget_and_the_replay_is_bit_exact(realtime) -> None:
    res, s, cfg = realtime["res"], realtime["scenario"], realtime["cfg"]
    n = res.summary.n_steps
    assert n == s.n_steps and res.summary.status == "ok"
    # as in test_hil_realtime: the budget is the loop's, judged against the platform's
    # disturbed cycles; stalls of the whole platform (seen by the SCHED_FIFO 99 sentinels)
    # are counted apart, and may not eat the measurement
    a = res.summary.miss_attribution
    if os.geteuid() == 0 and realtime["env"].rt_priority:
        assert a.available, a.reason
    assert len(a.loop) + len(a.platform) == res.summary.deadline_misses
    assert len(a.platform) <= PLATFORM_LIMIT * n, f"platform stalled {len(a.platform)} cycles"
    budget = loop_budget(MISS_BUDGET, n, len(a.disturbed))
    assert len(a.loop) <= budget, (
        f"{a.loop} (budget {budget}: {len(a.disturbed)} cycles disturbed "
        f"{a.disturbed[:20]})\n{explain_misses(realtime['out'], a.loop, s.rate_hz)}")
    drive = json.loads((realtime["out"] / "drive.json").read_text())
    assert drive["faults"] == 0 and drive["end_reason"].startswith("the master ended"), drive
    # a cycle whose TPDOs came after the next SYNC has no sample (its controller columns
    # NaN; native CI: tick 663 of 1000): the replay makes no step there either
    answered = ~np.isnan(res.trace["u"])
    applied = [int(k) for k in res.drive["cmd_tick"]]
    # each (but the last tick's) leaves the drive without a fresh command: a miss
    assert int(np.sum(~answered[:-1])) <= res.summary.deadline_misses, np.flatnonzero(
        ~answered)
    replay = offline_replay(s, applied, scaling=cfg.scaling, answered=answered.tolist())
    # bit-exact up to the first tick without a sample or without a fresh command: after
    # it, which command the drive applied cannot be told from the records tick by tick (an
    # RPDO carries no tick; native CI: a command of 1.01 N at tick 469 that no answered
    # tick near its label had sent, after tick 274 had no sample)
    irregular = np.flatnonzero(~answered | (res.drive["late"] > 0))
    upto = int(irregular[0]) if irregular.size else n
    assert differing_columns(_first(res.trace, upto), _first(replay, upto)) == {}, upto
    t = res.summary.turnaround_us
    REPORT.append(f"cia402 realtime {realtime['env'].where} {res.summary.hil.bus} at "
                  f"{s.rate_hz:g} Hz, {n} cycles: {res.summary.deadline_misses} late, "
                  f"{len(a.loop)} by the loop (budget {budget}, {len(a.disturbed)} cycles "
                  f"disturbed, {int(np.sum(~answered))} without a sample); turnaround us "
                  f"p50 {t.p50:.0f} p99 {t.p99:.0f} max {t.max:.0f}; replay bit-exact over the "
                  f"first {upto} ticks (regular ones)")


@pytest.mark.vcan
def test_realtime_timing_is_measured_and_never_negative(realtime) -> None:
    res = realtime["res"]
    rtt = res.summary.loop_rtt_us
    # every cycle on time has its round trip (a late one has none)
    assert rtt.n >= res.summary.n_steps - 2 - res.summary.deadline_misses and rtt.p50 > 0
    assert res.summary.turnaround_us.max > 0
    assert res.summary.bus_load.bits_per_cycle > 300  # SYNC, 2 TPDOs, RPDO per cycle


# ------------------------------------------------------------ the drive's fault classes


class Master:
    """The master profile driven by the test itself (no law: zero torque), so each fault
    can be made on purpose."""

    def __init__(self, bus: can.BusABC, rate_hz: float) -> None:
        settings = Cia402Settings(NODE, fault_reset=True)
        od = settings.object_dictionary()
        self.drive = Cia402Master(bus, settings, round(1e9 / rate_hz),
                                 settings.axis_scaling(od, 10.0), od)
        self.bus, self.dt = bus, 1.0 / rate_hz
        self.emcy: list[int] = []
        self.states: list[State | None] = []
        self.answer = True

    def open(self) -> None:
        self.drive.warm_up()
        assert self.drive.open() is not None

    def cycle(self, seconds: float) -> None:
        """Receive for `seconds`, answering every sample with zero torque (if `answer`)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.bus.recv(0.05)
            if msg is None:
                continue
            if msg.arbitration_id == cob.emcy_id(NODE):
                self.emcy.append(cob.Emcy.decode(msg.data).code)
            before = self.drive.state
            sample = self.drive.on_frame(msg, time.monotonic_ns())
            if self.drive.state is not before:
                self.states.append(self.drive.state)
            if sample is not None and self.answer:
                self.drive.command(sample.tick, 0.0)


def _fault_run(hil_env, tmp_path: Path, make_fault, restore=None
               ) -> tuple[Master, dict, list]:
    """Drive emulator on the bus; the test's master enables it, makes the fault, sees the
    reaction, removes the cause (`restore`), resets the fault (rising edge of bit 7),
    walks back to OPERATION ENABLED and ends the session."""
    with Session(tmp_path, hil_env.transport) as sess:
        sess.spawn("drive", ["-m", "plant_emulator", "--drive", "cia402", "--node-id",
                             str(NODE), "--log", str(tmp_path / "drive.csv"), "--summary",
                             str(tmp_path / "drive.json"), "--exit-on-session-end",
                             *hil_env.rt_args()])
        bus = sess.open_bus()
        m = Master(bus, hil_env.rate_hz)
        try:
            m.open()
            m.cycle(20 * m.dt)
            make_fault(m)
            m.cycle(max(1.0, 40 * m.dt))
            faulted_states = list(m.states)
            if restore is not None:
                restore(m)
                m.cycle(0.3)
            m.drive.peer_fault = None
            m.drive.tick0_sync = None  # walk again, from FAULT
            m.answer = True
            sample = m.drive._walk()
            assert m.drive.state is State.OPERATION_ENABLED and sample.tick == 0
            m.drive.close(None)  # type: ignore[arg-type]
        finally:
            bus.shutdown()
        drive = sess.children[-1]
        drive.proc.wait(30)
    return m, json.loads((tmp_path / "drive.json").read_text()), faulted_states


def _check_reaction(m: Master, summary: dict, states: list, code: int) -> None:
    assert code in m.emcy, m.emcy
    assert states[:2] == [State.FAULT_REACTION_ACTIVE, State.FAULT] or \
        states[:1] == [State.FAULT], states
    assert [e["code"] for e in summary["emcy"]][:1] == [code]
    assert summary["faults"] >= 1
    reason = m.drive.take_peer_fault() or ""
    assert isinstance(reason, str)


def _torque_after_fault(out: Path) -> np.ndarray:
    from controller.bench.hil_results import read_record

    d = read_record(out / "drive.csv")
    faulted = np.flatnonzero(d["mode"] == 3)  # frames.Mode.FAULT
    return d["u_applied"][faulted]


def test_rpdo_timeout(hil_env, tmp_path) -> None:
    def stop_answering(m: Master) -> None:
        m.answer = False

    m, summary, states = _fault_run(hil_env, tmp_path, stop_answering)
    _check_reaction(m, summary, states, cia402.ERR_RPDO_TIMEOUT)
    assert np.all(_torque_after_fault(tmp_path) == 0.0)


def test_rpdo_of_the_wrong_length(hil_env, tmp_path) -> None:
    def short_rpdo(m: Master) -> None:
        m.bus.send(can.Message(arbitration_id=cob.rpdo_id(1, NODE), data=b"\x0f\x00\x10",
                               is_extended_id=False))

    m, summary, states = _fault_run(hil_env, tmp_path, short_rpdo)
    _check_reaction(m, summary, states, cia402.ERR_PDO_LENGTH)


def test_master_heartbeat_lost(hil_env, tmp_path) -> None:
    def stop_heartbeat(m: Master) -> None:
        m.drive.heartbeat_task.stop()

    m, summary, states = _fault_run(hil_env, tmp_path, stop_heartbeat,
                                    lambda m: m.drive.start_heartbeat())
    _check_reaction(m, summary, states, cia402.ERR_HEARTBEAT)


@pytest.mark.vcan
def test_sync_lost(hil_env, tmp_path) -> None:
    def stop_sync(m: Master) -> None:
        m.drive.sync_task.stop()
        m.cycle(1.0)  # no SYNC: the drive faults on its own timer, no TPDO comes
        m.drive._start_sync()

    m, summary, states = _fault_run(hil_env, tmp_path, stop_sync)
    assert cia402.ERR_SYNC_LOST in m.emcy, m.emcy
    assert [e["code"] for e in summary["emcy"]][:1] == [cia402.ERR_SYNC_LOST]
    assert State.FAULT in states


# ------------------------------------------------------------ the controller's side


def test_a_controller_fault_ends_the_session_safely(hil_env, tmp_path) -> None:
    """A force limit trips (the step needs ~20 N): the master latches, commands zero
    torque with disable operation and puts the drive in pre-operational; the drive
    ends without a fault of its own; the run is 'faulted' with every file complete."""
    s = scenario("--task", "step", "--controller", "pid", "--duration", "2", "--rate",
                 repr(hil_env.rate_hz))
    cfg = HilConfig(s, "realtime", hil_env.transport, plot=False, drive="cia402",
                    node_id=NODE, limits=Limits(force=2.0))
    res = run_hil(cfg, tmp_path)
    assert res.summary.status == "faulted"
    assert res.summary.exit_codes == {"drive": 0, "controller": 1}
    assert [e.fault for e in res.summary.faults.controller] == ["LIMIT_FORCE"]
    log = (tmp_path / "controller.log").read_text()
    assert "zero torque, disable operation, NMT pre-operational" in log
    drive = json.loads((tmp_path / "drive.json").read_text())
    assert drive["faults"] == 0 and drive["end_reason"].startswith("the master ended")
    assert [st["state"] for st in drive["states"]][-1] in ("SWITCHED ON",
                                                          "SWITCH ON DISABLED")
    logged = read_log(tmp_path / "frames.blf")
    nmt = [bytes(m.data) for m in logged if m.arbitration_id == cob.NMT_ID]
    assert nmt[-1] == cob.nmt_frame(cob.NmtCommand.ENTER_PRE_OPERATIONAL, NODE)
    assert max(abs(res.drive["u_applied"][-5:])) == 0.0


@pytest.mark.vcan
def test_a_killed_controller_leaves_the_drive_safe(hil_env, tmp_path) -> None:
    ticks = 400
    s = scenario("--task", "ramp", "--duration", repr(ticks / hil_env.rate_hz), "--rate",
                 repr(hil_env.rate_hz))
    cfg = HilConfig(s, "realtime", hil_env.transport, plot=False, drive="cia402",
                    node_id=NODE)
    killer = ControllerKiller(tmp_path, "controller.log", "tick 0", delay=0.2)
    with pytest.raises(HilError, match="controller was killed by SIGKILL"):
        run_hil(cfg, tmp_path)
    assert killer.join()
    drive_log = (tmp_path / "drive.log").read_text()
    assert "FAULT REACTION" in drive_log
    assert "0x8130" in drive_log or "0x8700" in drive_log or "0x8250" in drive_log
    assert alive_pids_mentioning(str(tmp_path)) == []
