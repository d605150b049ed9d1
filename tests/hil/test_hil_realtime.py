"""Real-time HIL, through the CLI (`main(["hil", ...])`): outputs, deadline budget, absolute
schedule, and tracking against the offline bench.

One run: ramp task, static compensator, 1000 cycles at the suite's rate (25 Hz in the
guest, 250 Hz natively; FRICTION_HIL_RATE).

Deadline budget. The drive counts every late tick. Stall sentinels (SCHED_FIFO 99, one
per CPU, `controller.bench.stall_sentinel`) split them: a tick whose window was at least half
stalled on every CPU at once (the guest's vCPU not running, a host preemption) is a
platform miss, reported but outside the loop's budget; every other late tick counts
against the loop's budget, judged against the platform measured in the same run
(`loop_budget`): 0.1 % of the cycles plus one per cycle in which some CPU's sentinel was
itself late (a host preempting one vCPU holds the node on it: CI once saw 6 loop misses
at 250 Hz on a machine whose drive woke up to 2.9 ms late, p99 1 ms, against 5 us
quiet). A negative control proves the split blames the loop when the loop is late: an
injected compute overrun of 1.5 periods must come out as a loop miss.

Tracking tolerance, derived. In real time the drive applies over interval k the newest
command that arrived before t_k+1; the only difference from the offline bench with the
wire model is therefore the hold on a missed deadline, which `drive.csv` records
(cmd_tick). (1) The offline bench replaying that hold schedule must equal the run bit
for bit. (2) Against the ideal bench (no misses), a miss at tick k applies a force error
d_k = u_applied,k - u_k for one period dt, i.e. a force impulse of d_k dt. In sliding
(the ramp with the static compensator: friction ~ b v + alpha0, cancelled by the
compensator, so the loop is the PID on the unit mass), the position response to a unit
force impulse is g(t), the impulse response of s / (s^3 + kd s^2 + kp s + ki); so
|x_hil - x_ideal| <= sum_k |d_k| dt max|g| (= 0.139 s for kp, kd, ki = 3, 6, 4), plus a
quantisation floor of 4 LSB of FEEDBACK.Position (a perturbation below one LSB can flip
the quantised feedback, a measurement error of one LSB that the loop passes at gain ~1).
The tracking figures (max |e|, rms e over the second half) then differ by at most that.
The bound does not hold through stick-slip (a reversal makes the break-away time, hence
the error, depend discontinuously on the force), hence the sliding task.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hil_helpers import REPORT, differing_columns, explain_misses, read_log, scenario
from overrun_node import with_overrun
from scipy import signal

from controller.bench.closed_loop import Trace, WireModel
from controller.bench.hil_results import offline_replay, read_record
from controller.bench.metrics import second_half, summarize
from controller.bench.stall_sentinel import loop_budget
from controller.bus.own.dbc import signal_format
from controller.cli.main import main
from controller.law.params import ControllerParams
from controller.runtime import realtime

# In the vcan0 guest too (marked vcan): the real-time run on SocketCAN, its kernel receive
# timestamps and the deadline budget there. The overrun's accounting is the loop's own
# logic, whatever the bus: native only.

CYCLES = 1000
MISS_BUDGET = 0.001  # at most 0.1 % of the cycles late by the loop's fault
PLATFORM_LIMIT = 0.05  # more cycles than this lost to platform stalls: nothing measured
OVERRUN_CYCLES, OVERRUN_TICK = 200, 100
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run(hil_env, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("realtime")
    duration = CYCLES / hil_env.rate_hz
    argv = ["--task", "ramp", "--controller", "static", "--duration", repr(duration),
            "--rate", repr(hil_env.rate_hz), "--mode", "realtime", "--transport",
            hil_env.transport, "--out", str(out), "--json", "--stale-cycles", "10",
            "--sentinel", *hil_env.rt_args()]
    assert main(["hil", *argv]) == 0
    summary = json.loads((out / "summary.json").read_text())
    s = scenario("--task", "ramp", "--controller", "static", "--duration", repr(duration),
                 "--rate", repr(hil_env.rate_hz))
    return {"out": out, "summary": summary, "scenario": s,
            "drive": read_record(out / "drive.csv"), "trace": read_record(out / "trace.csv"),
            "env": hil_env}


@pytest.mark.vcan
def test_cli_writes_frame_log_timing_trace_and_summary(run) -> None:
    out, summary = run["out"], run["summary"]
    assert (out / "trace.png").read_bytes()[:8] == PNG_MAGIC
    logged = read_log(out / "frames.blf")
    tx = {**summary["frames"]["drive_tx"], **summary["frames"]["controller_tx"]}
    assert len(logged) == sum(tx.values()) == summary["frames"]["logged"]
    timing = read_record(out / "timing.csv")
    assert len(timing["tick"]) == CYCLES
    for key in ("max_abs_error_m", "rms_error_m", "stick_fraction", "max_abs_force_n",
                "deadline_misses", "turnaround_us", "compute_us", "wakeup_lateness_us",
                "frames", "cpu", "bus_load"):
        assert key in summary
    for key in ("p50", "p99", "p99_9", "max"):
        assert summary["turnaround_us"][key] > 0
    assert summary["frames"]["drive"]["rejected_total"] == 0
    assert summary["frames"]["controller"]["rejected_total"] == 0
    assert summary["frames"]["drive"]["lost"] == summary["frames"]["controller"]["lost"] == 0


def _stall_text(m: dict) -> str:
    a, st = m["miss_attribution"], m["platform_stalls"]
    if not a["available"]:
        return f"misses not attributed ({a['reason']})"
    return (f"{a['loop_misses']} by the loop {a['loop_ticks'][:10]}, {a['platform_misses']} "
            f"in platform stalls {a['platform_ticks'][:10]} ({st['intervals']} stalls on all "
            f"CPUs, max {st['ms_max']:.1f} ms, total {st['ms_total']:.1f} ms; "
            f"{a['disturbed_cycles']} cycles disturbed on some CPU)")


@pytest.mark.vcan
def test_deadline_misses_within_budget(run) -> None:
    m = run["summary"]
    t, c, w = m["turnaround_us"], m["compute_us"], m["wakeup_lateness_us"]
    a = m["miss_attribution"]
    REPORT.append(
        f"realtime {run['env'].where} {m['hil']['bus']} at {m['rate_hz']:g} Hz, {CYCLES} "
        f"cycles: misses {m['deadline_misses']}: {_stall_text(m)}; "
        f"turnaround us p50 {t['p50']:.0f} p99 {t['p99']:.0f} p99.9 {t['p99_9']:.0f} max "
        f"{t['max']:.0f}; controller compute p50 {c['controller']['p50']:.0f} p99 "
        f"{c['controller']['p99']:.0f} max {c['controller']['max']:.0f}; wake-up lateness "
        f"p50 {w['p50']:.0f} p99 {w['p99']:.0f} max {w['max']:.0f}")
    if os.geteuid() == 0 and run["env"].rt_priority:
        assert a["available"], a["reason"]  # as root the sentinels must outrank the nodes
    assert a["loop_misses"] + a["platform_misses"] == m["deadline_misses"]
    assert a["platform_misses"] <= PLATFORM_LIMIT * CYCLES, (
        f"the platform stalled {a['platform_misses']} of {CYCLES} cycles: no timing measured")
    budget = loop_budget(MISS_BUDGET, CYCLES, a["disturbed_cycles"])
    assert a["loop_misses"] <= budget, (
        f"{a['loop_ticks']} (budget {budget}: {a['disturbed_cycles']} cycles disturbed "
        f"{a['disturbed_ticks'][:20]})\n"
        f"{explain_misses(run['out'], a['loop_ticks'], m['rate_hz'])}")


@pytest.fixture(scope="module")
def overrun(hil_env, tmp_path_factory) -> dict:
    """Negative control: the controller busy-waits 1.5 periods before answering one tick.
    Run with the defaults (no --rt-priority, no --sentinel): auto scheduling, sentinels on."""
    out = tmp_path_factory.mktemp("overrun")
    us = round(1.5e6 / hil_env.rate_hz)
    argv = ["--task", "ramp", "--controller", "static", "--duration",
            repr(OVERRUN_CYCLES / hil_env.rate_hz), "--rate", repr(hil_env.rate_hz), "--mode",
            "realtime", "--transport", hil_env.transport, "--out", str(out),
            "--no-plot"]
    with with_overrun(OVERRUN_TICK, us), \
            contextlib.redirect_stdout(io.StringIO()) as printed:
        assert main(["hil", *argv]) == 0
    return {"summary": json.loads((out / "summary.json").read_text()), "us": us,
            "controller": read_record(out / "controller.csv"), "printed": printed.getvalue()}


def test_an_injected_overrun_is_counted_against_the_loop(overrun) -> None:
    m = overrun["summary"]
    a = m["miss_attribution"]
    REPORT.append(f"overrun control: {overrun['us']} us busy at tick {OVERRUN_TICK}: "
                  f"misses {m['deadline_misses']}: {_stall_text(m)}")
    c = overrun["controller"]
    row = int(np.flatnonzero(c["tick"] == OVERRUN_TICK)[0])
    assert c["compute_ns"][row] >= 1000 * overrun["us"]
    assert OVERRUN_TICK in m["late_ticks"]
    assert OVERRUN_TICK in a["loop_ticks"] and OVERRUN_TICK not in a["platform_ticks"]


def test_by_default_the_nodes_run_fifo_with_locked_memory_where_allowed(overrun) -> None:
    """Without --rt-priority: SCHED_FIFO 10 and locked memory where this user may (root
    here), else SCHED_OTHER and why; the sentinels ran by default, and the closing lines
    and summary.json put the misses next to the platform's."""
    m = overrun["summary"]
    rt = m["realtime"]
    allowed = realtime.plan(None, False, realtime.Privileges.of_process())
    for node in ("controller", "drive"):
        got = rt[node]
        if allowed.priority:
            assert (got["policy"], got["priority"], got["why"]) == ("SCHED_FIFO", 10, "")
        else:
            assert got["policy"] == "SCHED_OTHER" and "RLIMIT_RTPRIO" in got["why"]
        assert got["memory_locked"] == allowed.lock_memory
        assert got["asked"] == "SCHED_FIFO 10 and locked memory (auto)"
    a = m["miss_attribution"]
    assert a["available"] == bool(allowed.priority), a["reason"]  # sentinels by default
    assert (rt["misses"], rt["cycles"]) == (m["deadline_misses"], OVERRUN_CYCLES)
    if a["available"]:
        assert (rt["loop_misses"], rt["platform_misses"]) == (a["loop_misses"],
                                                              a["platform_misses"])
        assert rt["platform_gaps"] == m["platform_stalls"]["intervals"]
        assert rt["disturbed_cycles"] == a["disturbed_cycles"]
        line = (f"misses {rt['misses']} of {OVERRUN_CYCLES} ({100 * rt['miss_fraction']:.3f} "
                f"%): {rt['loop_misses']} by the loop, {rt['platform_misses']} in platform "
                f"stalls; the platform: {rt['platform_gaps']} gaps over "
                f"{rt['platform_gap_ms']:.1f} ms, {rt['disturbed_cycles']} cycles disturbed "
                f"on some CPU")
        assert line in overrun["printed"].splitlines()
    assert any(x.startswith("nodes: controller SCHED_") for x in overrun["printed"].splitlines())


@pytest.mark.vcan
def test_schedule_is_absolute_and_lateness_separate_from_compute(run) -> None:
    d = run["drive"]
    period = round(1e9 / run["env"].rate_hz)
    due = d["wake_ns"] - d["lateness_ns"]  # the scheduled instant of each tick
    assert np.all(np.diff(due) == period)  # t_k = t_0 + k period exactly: no drift
    assert np.all(d["lateness_ns"] >= 0)
    assert np.all(d["compute_ns"] > 0)
    assert np.all(d["fb_tx_ns"] - d["wake_ns"] == d["compute_ns"])


@pytest.mark.vcan
def test_replay_of_the_hold_schedule_is_bit_exact(run) -> None:
    applied = run["drive"]["cmd_tick"].astype(int).tolist()
    replay = offline_replay(run["scenario"], applied)
    trace = run["trace"]
    assert len(trace["t"]) == CYCLES
    hil = Trace(1.0 / run["env"].rate_hz, trace)
    # trace.csv holds 10 significant digits; compare the drive's exact record instead
    hil.columns.update({k: run["drive"][k] for k in ("x", "v", "z", "F", "u_applied")})
    bad = differing_columns(hil, replay)
    assert {k: v for k, v in bad.items() if k in ("x", "v", "z", "F", "u_applied")} == {}


def _impulse_peak() -> float:
    p = ControllerParams()
    t = np.linspace(0.0, 30.0, 30001)
    _, g = signal.impulse(signal.lti([1.0, 0.0], [1.0, p.kd, p.kp, p.ki]), T=t)
    return float(np.max(np.abs(g)))


@pytest.mark.vcan
def test_tracks_the_offline_bench_within_the_derived_tolerance(run) -> None:
    s, d = run["scenario"], run["drive"]
    ideal = offline_replay(s)
    wire = WireModel.can()
    replay = offline_replay(s, d["cmd_tick"].astype(int).tolist())
    u_cmd = np.array([wire.force(u) for u in replay["u"]])
    force_error = np.abs(d["u_applied"] - u_cmd)
    dt = 1.0 / s.rate_hz
    lsb = signal_format("FEEDBACK", "Position").scale
    tol = float(np.sum(force_error) * dt * _impulse_peak() + 4 * lsb)
    h = second_half(ideal)
    dx = float(np.max(np.abs(d["x"][h] - ideal["x"][h])))
    m = run["summary"]
    m0 = dataclasses.asdict(summarize(ideal))
    REPORT.append(f"realtime tracking: max|e| {m['max_abs_error_m']:.3e} m vs offline "
                  f"{m0['max_abs_error_m']:.3e}, rms {m['rms_error_m']:.3e} vs "
                  f"{m0['rms_error_m']:.3e}; max |dx| {dx:.2e} <= tol {tol:.2e} m "
                  f"({int(np.sum(force_error > 0))} held ticks)")
    assert dx <= tol
    assert abs(m["max_abs_error_m"] - m0["max_abs_error_m"]) <= tol
    assert abs(m["rms_error_m"] - m0["rms_error_m"]) <= tol
    assert m["stick_fraction"] == m0["stick_fraction"] == 0.0


@pytest.mark.vcan
def test_nodes_report_cpu(run) -> None:
    cpu = run["summary"]["cpu"]
    for node in ("drive", "controller"):
        assert cpu[node]["user_s"] > 0 and cpu[node]["loop_s"] > 0
    assert Path(run["out"] / "drive.json").exists()


@pytest.mark.vcan
def test_latencies_are_never_negative(run) -> None:
    """feedback_latency_us (the controller's receive timestamp of FEEDBACK(k) minus the
    drive's instant just before it sent the frame) and loop_rtt_us (the drive's receive
    timestamp of FORCE_CMD(k) minus the same instant) were negative in every row of a demo
    run, when the send instant was taken after the send had returned."""
    timing = read_record(run["out"] / "timing.csv")
    for name in ("feedback_latency_us", "loop_rtt_us", "turnaround_us"):
        values = timing[name][np.isfinite(timing[name])]
        assert len(values) > 0.9 * CYCLES, name
        assert float(np.min(values)) >= 0.0, (name, float(np.min(values)))


#: A platform stall made by real processes: one SCHED_FIFO 99 busy loop per CPU, all at
#: once, for MS milliseconds (above the nodes and level with the sentinels, so neither
#: runs: what a hypervisor's descheduling looks like from inside).
HOG = """
import os, sys, time
ms = float(sys.argv[1])
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))  # forks on time, under load too
start = time.monotonic() + 0.1
pids = []
for cpu in sorted(os.sched_getaffinity(0)):
    pid = os.fork()
    if pid == 0:
        os.sched_setaffinity(0, {cpu})
        time.sleep(max(0.0, start - time.monotonic()))
        while time.monotonic() < start + ms / 1e3:
            pass
        os._exit(0)
    pids.append(pid)
for pid in pids:
    os.waitpid(pid, 0)
"""


def test_a_fault_in_a_platform_stall_is_named_with_it(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Every CPU held for 2.5 command timeouts mid-run: the drive's command timeout trips
    (a fault, exit 1), and the closing lines say the fault came with the platform stall
    and how long it was (the issue: a demo faulted at 4.3 s under load, with nothing to
    tell that the machine had stalled)."""
    if realtime.plan(99, False, realtime.Privileges.of_process()).priority != 99:
        pytest.fail("the stall is made at SCHED_FIFO 99: run the HIL suite as root")
    import subprocess
    import sys
    import threading
    import time

    out = tmp_path / "stall"
    rate = hil_env.rate_hz
    ms = 2.5 * 10 * 1e3 / rate  # --cmd-timeout-cycles 10

    def stall_when_running() -> None:
        part = out / "drive.csv.part"
        end = time.monotonic() + 120
        while time.monotonic() < end:
            if part.exists() and part.read_bytes().count(b"\n") > 0.25 * CYCLES:
                subprocess.run([sys.executable, "-c", HOG, repr(ms)], check=True)
                return
            time.sleep(0.01)

    hog = threading.Thread(target=stall_when_running, daemon=True)
    hog.start()
    argv = ["--task", "ramp", "--controller", "static", "--duration", repr(CYCLES / rate),
            "--rate", repr(rate), "--transport", hil_env.transport, "--out", str(out),
            "--no-plot", *hil_env.rt_args()]
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        rc = main(["hil", *argv])
    hog.join(30)
    text = printed.getvalue()
    rt = json.loads((out / "summary.json").read_text())["realtime"]
    assert rc == 1 and rt["fault_tick"] is not None, text
    assert rt["stall_at_fault_ms"] >= 10 * 1e3 / rate, text  # a whole timeout's worth
    assert (f"the fault at tick {rt['fault_tick']} came with a platform stall: every CPU "
            f"stalled {rt['stall_at_fault_ms']:.1f} ms at once from 10 periods before it "
            "to 20 after" in text.splitlines()), text
