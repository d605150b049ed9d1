"""A disk that fills up under the harness' frame log ("disk full names ENOSPC
and the file in summary.json, and what was written so far reads back"), on both drive
profiles: the BLF on a real 256 KiB tmpfs (root), the run's other files beside it on the
test's disk, both nodes in lockstep at normal priority (the disk fills within seconds
whatever the machine's speed; at SCHED_FIFO the lockstep nodes starve the logger, which
then fills the disk only as it drains at the end: the same error, named after the run).
Before: the logger's notifier thread died with a traceback, the run went on without a
frame log and summary.json said only "the frame logger did not finish". About 4 s
(friction-hil) and 13 s (cia402) on udp-loopback here."""

from __future__ import annotations

import itertools
import json

import can
import pytest

from controller.cli.main import main
from tests.disk_full import small_disk

#: A frame of every cycle, per profile: FEEDBACK, SYNC.
CYCLIC = {"friction-hil": 0x010, "cia402": 0x080}
#: The controller's last line as it leaves the drive safe, per profile.
SAFE = {"friction-hil": "sent zero force for tick",
        "cia402": "the controller is leaving: zero torque, disable operation"}


@pytest.mark.parametrize("drive", ["friction-hil", "cia402"])
def test_a_full_disk_under_the_frame_log_ends_the_run_named_and_the_log_reads_back(
        hil_env, tmp_path, capsys: pytest.CaptureFixture[str], drive: str  # type: ignore[no-untyped-def]
) -> None:
    out = tmp_path / "hil"
    with small_disk(tmp_path / "disk", "256k") as disk:
        blf = disk / "frames.blf"
        rc = main(["hil", "--task", "sine", "--controller", "pid", "--duration", "120",
                       "--rate", "1000", "--mode", "lockstep", "--transport",
                       hil_env.transport, "--drive", drive, "--out", str(out),
                       "--frame-log", str(blf), "--no-plot"])
        err = capsys.readouterr().err
        why = f"ENOSPC (No space left on device) writing {blf}"
        assert rc == 1, err
        failed = [line for line in err.splitlines() if "run failed" in line]
        assert failed == [f"friction-hil hil: run failed: the frame log stopped: {why}; "
                          "stopped the run (both nodes at zero force)"], err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "failed" and why in summary["error"]
        assert summary["record_errors"] == {"logger": why}
        logger = json.loads((out / "logger.json").read_text())
        assert logger["error"] == why  # frames_kept: 0 if it filled before a checkpoint
        with can.LogReader(blf) as reader:
            frames = list(reader)
    assert len(frames) == logger["frames_kept"] < logger["frames"]
    # in the order received; the stamps are the kernel's, taken per sender as it delivers
    # (two nodes on two CPUs): CI saw one frame 1.5 us older than the one before it
    stamps = [m.timestamp for m in frames]
    assert all(b - a > -1e-3 for a, b in itertools.pairwise(stamps)), stamps
    assert not frames or stamps[-1] - stamps[0] < 120.0
    assert not frames or CYCLIC[drive] in {m.arbitration_id for m in frames}
    ctrl_log = (out / "controller.log").read_text()
    assert SAFE[drive] in ctrl_log, ctrl_log[-2000:]
