"""Fault classes against each node, injected from this process on the same bus.

The node under test runs as its own process; the test impersonates the other node
(`FakeDrive` / `FakeController` of tests/hil/fakes.py) and the harness' logger
records the bus. Each class must give its specified reaction (rejected and counted,
latched fault with zero force, safe torque off on command timeout), a clear log line,
and the frame log must hold every frame the injector sent.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fakes import FakeController, FakeDrive
from hil_helpers import missing_from_log, read_log

from controller.bench.fault_injector import (
    Injector,
    corrupt_crc,
    feedback,
    force_command,
    out_of_range_feedback,
    out_of_range_force,
    reserved_bits,
    truncate,
    unknown_id_frame,
)
from controller.bench.hil_results import read_record
from controller.bench.processes import Session
from controller.bus.own import dbc, frames

WIRE_025 = frames.from_raw(dbc.signal_format("FORCE_CMD", "Force"),
                           frames.quantize(dbc.signal_format("FORCE_CMD", "Force"), 0.25).raw)


@contextlib.contextmanager
def realtime_priority(env) -> Iterator[None]:
    """This (impersonating) process at the nodes' SCHED_FIFO priority, if root."""
    old = os.sched_getscheduler(0), os.sched_getparam(0)
    if env.rt_priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(env.rt_priority))
    try:
        yield
    finally:
        if env.rt_priority:
            os.sched_setscheduler(0, old[0], old[1])


@dataclass
class Outcome:
    summary: dict
    log: str
    sent: list
    logged: list
    record: dict
    fake: object


def run_node(env, out: Path, node: str, args: list[str], drive_fn) -> Outcome:
    """Start `node` (controller / drive) on a fresh bus, run `drive_fn(injector, child)`."""
    with Session(out, env.transport) as sess:
        module = ["-m", "controller", "run"] if node == "controller" else ["-m",
                                                                           "plant_emulator"]
        child = sess.spawn(node, [*module, *args, *env.rt_args(), "--log",
                                  str(out / f"{node}.csv"), "--summary",
                                  str(out / f"{node}.json")])
        bus = sess.open_bus()
        inj = Injector(bus)
        try:
            with realtime_priority(env):
                fake = drive_fn(inj, child)
        finally:
            bus.shutdown()
        if node == "drive":  # it ends by itself after its last tick
            child.proc.wait(60.0)
        child.stop(grace=30.0)
    return Outcome(json.loads((out / f"{node}.json").read_text()),
                   (out / f"{node}.log").read_text(), inj.sent, read_log(out / "frames.blf"),
                   read_record(out / f"{node}.csv"), fake)


def drive_with_rearm(script: list[list], rate: float):
    """A `run_node` drive function playing `script` from a fake drive, where each
    ["rearm"] step sends SIGUSR1 (the re-arm request) to the node under test."""

    def go(inj: Injector, child) -> FakeDrive:
        for j, items in enumerate(script):
            if items == ["rearm"]:
                script[j] = [lambda: os.kill(child.proc.pid, signal.SIGUSR1)]
        fake = FakeDrive(inj, rate)
        fake.run(script, tail_s=0.3)
        return fake

    return go


def statuses(fake, source: str) -> list[frames.Status]:
    kind = frames.Status
    return [f for _t, f in fake.replies(kind) if f.source == source] \
        if isinstance(fake, FakeDrive) else \
        [d for r in fake.received if isinstance(d := r.decoded(), kind) and d.source == source]


# ------------------------------------------------------------------ the controller


CTRL_ARGS = ["--task", "step", "--controller", "static", "--idle-exit", "60"]


@pytest.fixture(scope="module")
def mixed(hil_env, tmp_path_factory) -> Outcome:
    """One controller through every frame-level fault class, N = 10 stale cycles."""
    script: list[list] = [[(feedback(0.0, 0.0, k), "feedback")] for k in range(200)]
    script[20] = [(corrupt_crc(feedback(0.0, 0.0, 20)), "crc")]
    script[30] = [(truncate(feedback(0.0, 0.0, 30), 6), "dlc")]
    script[40] = [(out_of_range_feedback(40), "range")]
    script[50] += [(unknown_id_frame(i), "unknown") for i in range(3)]
    script[60] += [(feedback(0.0, 0.0, 60), "repeat")]
    for k in (70, 71, 72):
        script[k] = []  # skipped ticks: FEEDBACK(73) follows FEEDBACK(69)
    for k in range(100, 150):
        script[k] += [(unknown_id_frame(10 + 4 * k + j), "flood") for j in range(4)]

    def go(inj: Injector, _child) -> FakeDrive:
        fake = FakeDrive(inj, hil_env.rate_hz)
        fake.run(script, tail_s=0.3)
        return fake

    args = [*CTRL_ARGS, "--rate", repr(hil_env.rate_hz), "--stale-cycles", "10"]
    return run_node(hil_env, tmp_path_factory.mktemp("mixed"), "controller", args, go)


def _answered(o: Outcome) -> list[int]:
    return [f.tick for _t, f in o.fake.replies(frames.ForceCommand)]


@pytest.mark.parametrize(("reason", "count", "tick", "flag"), [
    ("BadCrc", 1, 20, frames.Fault.CRC_ERROR),
    ("WrongDlc", 1, 30, frames.Fault.DLC_ERROR),
    ("OutOfRange", 1, 40, frames.Fault.RANGE_ERROR),
    ("Repeated", 1, 60, frames.Fault.COUNTER_ERROR),
])
def test_controller_rejects_counts_and_flags(mixed, reason, count, tick, flag) -> None:
    assert mixed.summary["rx"]["rejected"].get(reason) == count
    assert f"[{reason}]" in mixed.log
    answered = _answered(mixed)
    assert answered.count(tick % 256) == (1 if reason == "Repeated" else 0)
    status = next(s for s in statuses(mixed.fake, "CONTROLLER") if s.tick > tick)
    assert flag in status.faults, status


def test_controller_counts_skipped_ticks_as_lost(mixed) -> None:
    rx = mixed.summary["rx"]
    # ticks 70..72 never sent, and 20, 30, 40 rejected: the valid stream skips 4 times
    assert rx["lost"] == 6 and rx["skips"] == 4
    assert "FEEDBACK (0x010): counter 69 -> 73, 3 frame(s) lost [Skipped]" in mixed.log
    assert set(mixed.record["tick"].astype(int)) == set(range(200)) - {20, 30, 40, 70, 71, 72}
    status = next(s for s in statuses(mixed.fake, "CONTROLLER") if s.tick > 73)
    assert frames.Fault.COUNTER_ERROR in status.faults


def test_controller_rejects_unknown_ids_and_a_flood(mixed) -> None:
    assert mixed.summary["rx"]["rejected"]["UnknownId"] == 3 + 200
    assert "rejected 0x700: arbitration ID not in the DBC [UnknownId]" in mixed.log
    assert "further UnknownId messages suppressed" in mixed.log
    answered = _answered(mixed)
    assert len(answered) == len(set(answered)) == 200 - 6  # every valid tick, once
    # no fault while the script ran; once the feedback stops for good it goes stale
    assert [e["tick"] for e in mixed.summary["fault_events"]] in ([], [199])


def test_controller_frame_log_holds_everything_injected(mixed) -> None:
    assert len(mixed.sent) == 194 + 3 + 3 + 1 + 200
    assert not missing_from_log(mixed.sent, mixed.logged)


def test_a_paused_controller_does_not_take_its_own_pause_for_stale_feedback(
        hil_env, tmp_path) -> None:
    """The controller's process is held (SIGSTOP: as a write blocked on the disk or a
    preempted vCPU holds it) for 1.5 stale windows right after it answered FEEDBACK(100);
    the drive goes on at its rate, so FEEDBACK frames queue behind four foreign ones. The
    bus was never silent: on resuming, the controller judges staleness by when each frame
    arrived (its kernel stamp), not by when it read it, so nothing latches; it flags the
    cycles it answered a period late instead. (CI32 on 12-24: FEEDBACK_STALE at tick 134
    of the flood above, beside a busy process per core.)"""
    n, pause, ticks = 10, 15, 200

    def go(inj: Injector, child) -> FakeDrive:
        fake = FakeDrive(inj, hil_env.rate_hz)

        def hold_after_the_reply_to_100() -> None:
            fake.wait_for_reply(frames.ForceCommand, 100, timeout_s=60.0)
            os.kill(child.proc.pid, signal.SIGSTOP)

        script: list[list] = [[(feedback(0.0, 0.0, k), "feedback")] for k in range(ticks)]
        script[100] += [hold_after_the_reply_to_100,
                        *[(unknown_id_frame(j), "unknown") for j in range(4)]]
        script[100 + pause] += [lambda: os.kill(child.proc.pid, signal.SIGCONT)]
        try:
            fake.run(script, tail_s=0.3)
        finally:
            os.kill(child.proc.pid, signal.SIGCONT)
        return fake

    args = [*CTRL_ARGS, "--rate", repr(hil_env.rate_hz), "--stale-cycles", str(n)]
    o = run_node(hil_env, tmp_path, "controller", args, go)
    assert [e["tick"] for e in o.summary["fault_events"]] in ([], [ticks - 1]), o.log
    assert o.summary["rx"]["rejected"]["UnknownId"] == 4
    answered = _answered(o)
    assert len(answered) == len(set(answered)) == ticks  # every tick, once
    assert o.summary["behind"] >= pause // 2  # the queued cycles, answered late
    assert not missing_from_log(o.sent, o.logged)


def test_invalid_or_stopped_feedback_latches_zero_force_until_rearmed(hil_env, tmp_path
                                                                     ) -> None:
    n, rate = 5, hil_env.rate_hz
    fb = [[(feedback(0.0, 0.0, k), "feedback")] for k in range(130)]
    script: list[list] = fb[:20]
    script += [[(corrupt_crc(feedback(0.0, 0.0, k)), "crc")] for k in range(20, 30)]
    script += [["rearm"], *fb[31:50]]  # tick 30: re-arm
    script += [[] for _ in range(50, 70)]  # silence: 20 periods > N = 5
    script += [*fb[70:90], ["rearm"], *fb[91:130]]  # tick 90: re-arm

    go = drive_with_rearm(script, rate)

    args = [*CTRL_ARGS, "--rate", repr(rate), "--stale-cycles", str(n)]
    o = run_node(hil_env, tmp_path, "controller", args, go)
    events = [e for e in o.summary["fault_events"] if e["tick"] < 129]  # not the end
    assert [(e["fault"], e["tick"]) for e in events] == [("FEEDBACK_STALE", 19),
                                                         ("FEEDBACK_STALE", 49)], events
    assert o.summary["rx"]["rejected"]["BadCrc"] == 10
    assert "LATCHED FAULT FEEDBACK_STALE at tick 19: no valid FEEDBACK for" in o.log
    assert "invalid FEEDBACK frames rejected meanwhile (last: BadCrc)" in o.log
    assert "LATCHED FAULT FEEDBACK_STALE at tick 49: no valid FEEDBACK for" in o.log
    assert o.log.count("re-armed (SIGUSR1) after FEEDBACK_STALE") == 2
    cmds = {f.tick: f.force for _t, f in o.fake.replies(frames.ForceCommand)}
    assert all(cmds[k] != 0.0 for k in range(20))
    assert all(cmds[k] != 0.0 for k in range(33, 50))  # re-armed after the invalid run
    assert all(cmds[k] == 0.0 for k in range(70, 90))  # latched: zero force
    assert all(cmds[k] != 0.0 for k in range(93, 130))  # re-armed
    faulted = [s for s in statuses(o.fake, "CONTROLLER") if s.mode is frames.Mode.FAULT]
    assert faulted and all(frames.Fault.FEEDBACK_STALE in s.faults for s in faulted)
    assert not missing_from_log(o.sent, o.logged)


def test_hard_limits_latch_with_zero_force(hil_env, tmp_path) -> None:
    rate = hil_env.rate_hz
    segments = [(2.0, 0.0), (1.0, 0.75), (0.0, 0.0)]  # position, velocity, force (u ~ 3 N)
    script: list[list] = []
    k = 0
    for i, (x, v) in enumerate(segments):
        for _ in range(20):
            script.append([(feedback(x, v, k), "feedback")])
            k += 1
        if i < len(segments) - 1:
            script.append(["rearm"])
            k += 1

    go = drive_with_rearm(script, rate)

    args = [*CTRL_ARGS, "--rate", repr(rate), "--force-limit", "2.5", "--x-max", "1.5",
            "--v-max", "0.5"]
    o = run_node(hil_env, tmp_path, "controller", args, go)
    assert [e["fault"] for e in o.summary["fault_events"]] == \
        ["LIMIT_POSITION", "LIMIT_VELOCITY", "LIMIT_FORCE"]
    assert "LATCHED FAULT LIMIT_POSITION at tick 0: x = 2.0 m outside [-3.0, 1.5]" in o.log
    assert "LATCHED FAULT LIMIT_VELOCITY at tick 21: |v| = 0.75 m/s > 0.5" in o.log
    assert "LATCHED FAULT LIMIT_FORCE at tick 42: |u| = " in o.log
    cmds = [f.force for _t, f in o.fake.replies(frames.ForceCommand)]
    assert len(cmds) == 60 and all(u == 0.0 for u in cmds)  # every cycle: zero force
    assert not missing_from_log(o.sent, o.logged)


# ------------------------------------------------------------------ the drive


def drive_args(env, ticks: int, timeout_cycles: int = 5) -> list[str]:
    return ["--mode", "realtime", "--rate", repr(env.rate_hz), "--duration",
            repr(ticks / env.rate_hz), "--cmd-timeout-cycles", str(timeout_cycles),
            "--start-delay", "0.5"]


def test_drive_rejects_bad_commands_and_never_applies_them(hil_env, tmp_path) -> None:
    ticks = 200
    skip = {"done": False}

    def hook(fake: FakeController):
        def answer(k: int, alive: int, u: float) -> list:
            if k == 120 and not skip["done"]:
                skip["done"] = True
                fake.alive += 2  # Alive jumps by 3: two commands lost
                alive += 2
            items = [(force_command(u, k, alive), "command")]
            bogus = force_command(77.0, k, alive + 1)
            match k % 10:
                case 3:
                    items.append((corrupt_crc(bogus), "crc"))
                case 4:
                    items.append((truncate(bogus, 7), "dlc"))
                case 5:
                    items.append((out_of_range_force(k, alive + 1), "range"))
                case 6:
                    items.append((reserved_bits(bogus), "reserved"))
                case 7:
                    items.append((force_command(u, k, alive), "repeat"))
            return items
        return answer

    def go(inj: Injector, _child) -> FakeController:
        fake = FakeController(inj, force=0.25)
        fake.hook = hook(fake)
        fake.run(ticks / hil_env.rate_hz + 30.0, until_ticks=ticks)
        return fake

    o = run_node(hil_env, tmp_path, "drive", drive_args(hil_env, ticks), go)
    rej = o.summary["rx"]["rejected"]
    per_class = ticks // 10
    assert rej == {"BadCrc": per_class, "WrongDlc": per_class, "OutOfRange": per_class,
                   "ReservedBits": per_class, "Repeated": per_class}, rej
    assert o.summary["rx"]["lost"] == 2 and o.summary["rx"]["skips"] == 1
    assert set(o.record["u_applied"]) <= {0.0, WIRE_025}  # 77 N never applied
    assert o.summary["sto"] is None
    for reason in rej:
        assert f"[{reason}]" in o.log
    assert "rejected FORCE_CMD (0x011): CRC byte" in o.log
    status = [s for s in statuses(o.fake, "DRIVE") if s.tick > 13]
    assert frames.Fault.CRC_ERROR in status[0].faults
    assert not missing_from_log(o.sent, o.logged)


def test_command_timeout_gives_latched_safe_torque_off(hil_env, tmp_path) -> None:
    ticks, silent_from, resume_at, rearm_at, n = 200, 60, 100, 140, 5
    rearmed = {"done": False}

    def go(inj: Injector, child) -> FakeController:
        def answer(k: int, alive: int, u: float) -> list:
            if k == rearm_at and not rearmed["done"]:
                rearmed["done"] = True
                os.kill(child.proc.pid, signal.SIGUSR1)
            if silent_from <= k < resume_at:
                return []
            return [(force_command(u, k, alive), "command")]

        fake = FakeController(inj, force=0.25, hook=answer)
        fake.run(ticks / hil_env.rate_hz + 30.0, until_ticks=ticks)
        return fake

    o = run_node(hil_env, tmp_path, "drive", drive_args(hil_env, ticks, n), go)
    sto = o.summary["sto"]
    assert sto is not None and sto["reason"] == "cmd_timeout"
    # real time: the fake controller (this process, SCHED_OTHER) answers in time on a quiet
    # machine, and the timeout is at silent_from + n - 1; on a loaded one it may miss n
    # periods in a row earlier (CI: ticks 35..39), and the drive is right to time out there.
    # Either way the rule holds on the drive's record: n cycles with no new command (the
    # applied one held), then the safe stop.
    t = sto["tick"]
    assert n <= t <= silent_from + n - 1, sto
    cmd = dict(zip(o.record["tick"].astype(int), o.record["cmd_tick"].astype(int),
                   strict=True))
    assert all(cmd[k] == cmd[t - n] for k in range(t - n + 1, t)), \
        [cmd[k] for k in range(t - n, t + 1)]
    assert f"SAFE TORQUE OFF at tick {t}: no valid FORCE_CMD for {n} cycles" in o.log
    assert "re-armed at tick" in o.log
    u = dict(zip(o.record["tick"].astype(int), o.record["u_applied"], strict=True))
    assert all(u[k] == 0.0 for k in range(sto["tick"], rearm_at))  # stays off (latched)
    assert all(u[k] == WIRE_025 for k in range(rearm_at + 5, ticks))  # re-armed
    safe = [s for s in statuses(o.fake, "DRIVE") if s.mode is frames.Mode.SAFE_STOP]
    assert safe and all(frames.Fault.CMD_TIMEOUT in s.faults for s in safe)
    assert not missing_from_log(o.sent, o.logged)
