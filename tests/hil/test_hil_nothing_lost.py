"""Nothing lost and nothing left to chance when a run ends badly: killed or stopped
processes, a run that fails into a folder of an earlier one, the exit codes, and each
node's reaction to the other stopping."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
from fakes import FakeDrive
from hil_helpers import REPORT, alive_pids_mentioning, read_log

from controller.bench.fault_injector import Injector, feedback
from controller.bench.processes import Session
from controller.bus.own import frames
from controller.runtime.records import read_json


def _hil(hil_env, out: Path, *extra: str) -> subprocess.Popen[str]:  # type: ignore[no-untyped-def]
    argv = [sys.executable, "-m", "controller.cli.main", "hil", "--task", "ramp",
            "--controller", "static", "--rate", repr(hil_env.rate_hz), "--transport",
            hil_env.transport, "--out", str(out), "--no-plot", *hil_env.rt_args(), *extra]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, text: str, timeout: float = 300.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"{text!r} never appeared in {path}")


def test_a_killed_frame_logger_leaves_a_readable_log_with_its_start_time(hil_env,
                                                                          tmp_path) -> None:
    """kill -9 of the logger used to leave 8192 of 26000 frames and a header with start
    time 0; now it loses at most the last second."""
    with Session(tmp_path, hil_env.transport, logger_grace=1.0) as sess:
        assert sess.logger is not None
        bus = sess.open_bus()
        inj = Injector(bus)
        t_first = time.time()
        sent_at = []
        try:
            for k in range(300):  # 100 frames/s for 3 s
                inj.send(feedback(0.0, 0.0, k), "feedback")
                sent_at.append(time.monotonic())
                time.sleep(0.01)
            os.kill(sess.logger.proc.pid, signal.SIGKILL)
            killed = time.monotonic()
        finally:
            bus.shutdown()
    with can.LogReader(tmp_path / "frames.blf") as reader:
        start = reader.start_timestamp
        logged = [bytes(m.data) for m in reader]
    safe = [s.data for s, t in zip(inj.sent, sent_at, strict=True) if t < killed - 1.5]
    assert abs(start - t_first) < 1.0, (start, t_first)
    assert len(safe) > 100 and logged[:len(safe)] == safe
    REPORT.append(f"logger killed: {len(logged)} of {len(inj.sent)} frames in the BLF "
                  f"(all {len(safe)} sent up to 1.5 s before the kill)")


def test_sigterm_to_the_harness_stops_every_node_and_finishes_every_file(hil_env,
                                                                         tmp_path) -> None:
    proc = _hil(hil_env, tmp_path, "--task", "sine", "--duration", "600")
    _wait_for(tmp_path / "drive.log", "controller reports mode RUN")
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err  # ran, then failed
    summary = read_json(tmp_path / "summary.json")
    assert summary["status"] == "failed" and "stopped by SIGTERM" in summary["error"]
    for name in ("drive.csv", "controller.csv", "drive.json", "controller.json"):
        assert (tmp_path / name).exists(), name  # finished, renamed from .part
    assert not list(tmp_path.glob("*.part"))
    assert len(read_log(tmp_path / "frames.blf")) > 0
    assert alive_pids_mentioning(str(tmp_path)) == []


def test_kill_9_of_the_harness_leaves_the_streamed_records(hil_env, tmp_path) -> None:
    proc = _hil(hil_env, tmp_path, "--task", "sine", "--duration", "600")
    _wait_for(tmp_path / "drive.log", "controller reports mode RUN")
    time.sleep(2.5)
    proc.kill()
    proc.communicate(timeout=60)
    end = time.monotonic() + 60
    while alive_pids_mentioning(str(tmp_path)) and time.monotonic() < end:
        time.sleep(0.1)  # the children follow (PR_SET_PDEATHSIG)
    assert alive_pids_mentioning(str(tmp_path)) == []
    for name in ("drive.csv.part", "controller.csv.part"):
        lines = (tmp_path / name).read_text().splitlines()
        assert len(lines) > 1 + hil_env.rate_hz * 0.5, (name, len(lines))  # >= ~1 s of rows
        assert len(set(len(line.split(",")) for line in lines)) == 1  # no cut row
    with can.LogReader(tmp_path / "frames.blf") as reader:
        assert reader.start_timestamp > 1e9 and len(list(reader)) > 0


def test_a_failed_run_in_an_old_folder_leaves_no_old_results(hil_env, tmp_path) -> None:
    (tmp_path / "summary.json").write_text('{"status": "ok", "old": true}\n')
    (tmp_path / "trace.png").write_bytes(b"old")
    (tmp_path / "notes.txt").write_text("mine")
    proc = _hil(hil_env, tmp_path, "--task", "sine", "--duration", "600", "--timeout", "3")
    _out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    summary = read_json(tmp_path / "summary.json")
    assert summary["status"] == "failed" and "still running after 3 s" in summary["error"]
    assert "old" not in summary and not (tmp_path / "trace.png").exists()
    assert (tmp_path / "notes.txt").read_text() == "mine"  # not a run's file: kept


def test_exit_codes_say_ran_faulted_or_could_not_run(hil_env, tmp_path) -> None:
    ok = _hil(hil_env, tmp_path / "ok", "--duration", repr(100 / hil_env.rate_hz))
    assert ok.wait(300) == 0, ok.communicate()[1]
    faulted = _hil(hil_env, tmp_path / "faulted", "--duration", repr(200 / hil_env.rate_hz),
                   "--force-limit", "0.5")  # the static compensator needs ~1 N
    assert faulted.wait(300) == 1, faulted.communicate()[1]
    summary = read_json(tmp_path / "faulted" / "summary.json")
    assert summary["status"] == "faulted"
    assert summary["faults"]["controller"][0]["fault"] == "LIMIT_FORCE"
    bad = _hil(hil_env, tmp_path / "bad", "--duration", "1", "--start-delay", "-1")
    _out, err = bad.communicate(timeout=120)
    assert bad.returncode == 2 and "--start-delay" in err


def test_the_controller_latches_when_the_drive_reports_safe_stop(hil_env, tmp_path) -> None:
    """In one demo run the controller stayed in RUN through 1187 SAFE_STOP status frames
    while its integral wound up."""
    status = [frames.encode_status(frames.Status("DRIVE", frames.Mode.SAFE_STOP,
                                                 frames.Fault.CMD_TIMEOUT, k, k % 16))
              for k in range(100)]
    script = [[(feedback(-0.01, 0.0, k), "feedback")] for k in range(100)]
    script[40].append((status[40], "drive safe stop"))
    with Session(tmp_path, hil_env.transport) as sess:
        ctrl = sess.spawn("controller", ["-m", "controller", "run", "--task", "ramp",
                                         "--duration", "100", "--controller", "static",
                                         "--rate",
                                         repr(hil_env.rate_hz), "--stale-cycles", "50",
                                         "--idle-exit", "60", *hil_env.rt_args(), "--log",
                                         str(tmp_path / "controller.csv"), "--summary",
                                         str(tmp_path / "controller.json")])
        bus = sess.open_bus()
        try:
            fake = FakeDrive(Injector(bus), hil_env.rate_hz)
            fake.run(script, tail_s=0.3)
        finally:
            bus.shutdown()
        ctrl.stop(grace=30.0)
    assert ctrl.proc.returncode == 1  # ran but faulted
    s = json.loads((tmp_path / "controller.json").read_text())
    assert [(e["fault"], e["tick"]) for e in s["fault_events"]] == [("PEER_FAULT", 40)]
    cmds = {f.tick: f.force for _t, f in fake.replies(frames.ForceCommand)}
    assert all(cmds[k] != 0.0 for k in range(40)) and all(cmds[k] == 0.0
                                                           for k in range(41, 100))


def test_a_stopped_controller_sends_zero_force_and_the_drive_goes_safe(hil_env,
                                                                       tmp_path) -> None:
    proc = _hil(hil_env, tmp_path, "--task", "sine", "--duration", "600")
    _wait_for(tmp_path / "drive.log", "controller reports mode RUN")
    time.sleep(1.0)
    for pid in alive_pids_mentioning(str(tmp_path / "controller.csv")):
        os.kill(pid, signal.SIGTERM)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err  # the controller ended before the run did
    drive_log = (tmp_path / "drive.log").read_text()
    assert "controller reports mode SAFE_STOP" in drive_log
    assert "SAFE TORQUE OFF" in drive_log and "reported SAFE_STOP" in drive_log
    ctrl_log = (tmp_path / "controller.log").read_text()
    assert "sent zero force for tick" in ctrl_log
    logged = read_log(tmp_path / "frames.blf")
    cmds = [frames.decode_can(m) for m in logged if m.arbitration_id == frames.FORCE_CMD_ID]
    assert isinstance(cmds[-1], frames.ForceCommand) and cmds[-1].force == 0.0
