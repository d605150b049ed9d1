"""The harness itself: no orphan processes on timeout or a crashed node, CLI errors, and
the offline bench's wire model (cheap checks, no bus needed for those)."""

from __future__ import annotations

import json
import math
import os
import signal
import time

import numpy as np
import pytest
from hil_helpers import REPORT, ControllerKiller, alive_pids_mentioning, bitwise_equal, scenario

from controller.bench.closed_loop import TRACE_COLUMNS, WIRE_COLUMNS, WireModel, run_closed_loop
from controller.bench.hil import run_hil
from controller.bench.processes import HilError, Session
from controller.bench.profiles import HilConfig
from controller.bus.own import frames
from controller.cli.main import main
from controller.law.pid import PID
from controller.law.reference import Reference, task
from plant_emulator.plant.stepper import Plant


def test_timeout_stops_every_node(hil_env, tmp_path) -> None:
    s = scenario("--task", "sine", "--duration", "600", "--rate", repr(hil_env.rate_hz))
    cfg = HilConfig(s, "realtime", hil_env.transport, timeout=2.0, plot=False,
                    log_frames=False)
    with pytest.raises(HilError, match="still running after 2 s"):
        run_hil(cfg, tmp_path)
    assert alive_pids_mentioning(str(tmp_path)) == []


def test_crashed_controller_is_reported_the_drive_goes_safe_and_nothing_is_left(
        hil_env, tmp_path) -> None:
    ticks = 300
    s = scenario("--task", "ramp", "--duration", repr(ticks / hil_env.rate_hz), "--rate",
                 repr(hil_env.rate_hz))
    cfg = HilConfig(s, "realtime", hil_env.transport, cmd_timeout_cycles=5, plot=False,
                    log_frames=False)

    killer = ControllerKiller(tmp_path, "drive.log", "controller reports mode RUN")
    with pytest.raises(HilError, match="controller was killed by SIGKILL"):
        run_hil(cfg, tmp_path)
    noticed = time.monotonic()
    killed_at = killer.join()
    assert killed_at and noticed - killed_at[0] < 1.0 + 5.0  # seen in 1 s; stopping: 5 s
    assert alive_pids_mentioning(str(tmp_path)) == []
    assert "SAFE TORQUE OFF" in (tmp_path / "drive.log").read_text()
    failed = json.loads((tmp_path / "summary.json").read_text())
    assert failed["status"] == "failed" and "controller was killed" in failed["error"]


def test_a_dead_controller_in_lockstep_stops_the_run_within_a_second(hil_env, tmp_path
                                                                      ) -> None:
    """Lockstep: the drive would wait 5 s per tick for a dead controller (safe stop after
    about 50 s); the harness must see the death itself and say who died."""
    s = scenario("--task", "sine", "--duration", "600", "--rate", "1000")
    cfg = HilConfig(s, "lockstep", hil_env.transport, plot=False, log_frames=False)
    killer = ControllerKiller(tmp_path, "controller.log", "drive reports mode RUN")
    with pytest.raises(HilError, match=r"controller was killed by SIGKILL \(exit code -9\)"):
        run_hil(cfg, tmp_path)
    stopped = time.monotonic()
    killed_at = killer.join()
    assert killed_at
    REPORT.append(f"lockstep, controller killed: run stopped {stopped - killed_at[0]:.2f} s "
                  "after the kill (nodes stopped and files finished included)")
    assert stopped - killed_at[0] < 1.0 + 5.0  # seen within 1 s, plus the nodes' stop grace
    assert alive_pids_mentioning(str(tmp_path)) == []


def test_a_frame_logger_that_cannot_finish_is_a_clear_error(hil_env, tmp_path) -> None:
    """A frozen logger cannot drain: it is killed after its grace, and that is reported
    (its file may be incomplete), never passed over."""
    sess = Session(tmp_path, hil_env.transport, logger_grace=1.0)
    with sess:
        assert sess.logger is not None
        os.kill(sess.logger.proc.pid, signal.SIGSTOP)
    assert sess.logger_rc == -signal.SIGKILL
    with pytest.raises(HilError, match=r"frame logger did not finish \(killed after the 1 s"):
        sess.check_logger()
    assert alive_pids_mentioning(str(tmp_path)) == []


def test_cli_reports_bad_arguments(capsys) -> None:
    assert main(["hil", "--task", "ramp", "--duration", "1", "--x-min", "1", "--x-max", "0"]) == 2
    err = capsys.readouterr().err
    assert "x_min 1.0 m must be below x_max 0.0 m" in err and "Limits(" not in err
    assert main(["hil", "--task", "nope", "--duration", "1"]) == 2


@pytest.mark.parametrize("value", [0.0, 1e-7, -0.3, 1.23456789, 3.999999, -4.2, 5.0])
def test_wire_model_is_the_codec_round_trip(value) -> None:
    wire = WireModel.can()
    fb = frames.decode(*frames.encode_feedback(frames.Feedback(value, -value, 3),
                                               saturate=True), 8)
    assert wire.feedback(value, -value) == (fb.position, fb.velocity)
    cmd = frames.decode(*frames.encode_force_command(frames.ForceCommand(100 * value, 3, 1),
                                                     saturate=True), 8)
    assert wire.force(100 * value) == cmd.force


def test_wire_hook_keeps_the_default_and_adds_wire_columns() -> None:
    ref = Reference(task("step"))
    plain = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5)
    ideal = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5,
                            wire=WireModel(lambda x, v: (x, v), lambda u: u))
    assert set(TRACE_COLUMNS) <= set(plain.names) and not set(WIRE_COLUMNS) & set(plain.names)
    for name in plain.names:
        assert bitwise_equal(plain[name], ideal[name]), name
    assert bitwise_equal(ideal["u_applied"], ideal["u"])
    held = run_closed_loop(PID(dt=1e-3), Plant(), ref, 0.5, wire=WireModel.can([-1] * 500))
    assert np.all(held["u_applied"] == 0.0) and math.isclose(held["x"][-1], 0.0, abs_tol=1e-6)
