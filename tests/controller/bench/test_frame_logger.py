"""The frame logger's BLF writer (controller.bench.frame_logger): readable at every
checkpoint, with its real start time, as if the logger were killed right after."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import can

from controller.bench.frame_logger import CheckpointedBLFWriter


def _frames(n: int, t0: float) -> list[can.Message]:
    return [can.Message(arbitration_id=0x10 + (i % 3), data=bytes([i % 256] * 8),
                        is_extended_id=False, timestamp=t0 + 1e-3 * i) for i in range(n)]


def test_a_checkpointed_blf_reads_back_without_the_writer_stopping(tmp_path: Path) -> None:
    path = tmp_path / "frames.blf"
    t0 = time.time()
    writer = CheckpointedBLFWriter(path, compression_level=0)
    sent = _frames(500, t0)
    for msg in sent[:300]:
        writer.on_message_received(msg)
    writer.checkpoint()
    for msg in sent[300:]:  # after the checkpoint: these may be lost by a kill
        writer.on_message_received(msg)
    killed = tmp_path / "killed.blf"
    shutil.copy(path, killed)  # the file as a kill -9 now would leave it
    with can.LogReader(killed) as reader:
        assert abs(reader.start_timestamp - t0) < 1e-3  # the real start, not 0
        got = list(reader)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in sent[:300]]
    assert abs(got[-1].timestamp - sent[299].timestamp) < 1e-6
    writer.stop()
    with can.LogReader(path) as reader:
        assert len(list(reader)) == 500


# ------------------------------------------------------------------------------ disk full


def test_a_full_disk_names_enospc_and_the_blf_reads_back_to_its_checkpoint(
        tmp_path: Path) -> None:
    """A 64 KiB tmpfs fills up under the writer (real ENOSPC). Before: the error went out
    of the notifier thread and the BLF ended in a half-written container. Now `error`
    names ENOSPC and the file, later frames are dropped (counted), and the file reads
    back with can.LogReader: exactly the frames up to the last checkpoint."""
    from tests.disk_full import small_disk

    with small_disk(tmp_path / "disk") as disk:
        path = disk / "frames.blf"
        writer = CheckpointedBLFWriter(path, compression_level=0)
        sent = _frames(4000, time.time())  # 48 B a frame: 190 KB, three times the disk
        for i, msg in enumerate(sent):
            writer.on_message_received(msg)
            if i % 200 == 199:
                writer.checkpoint()
        writer.stop()  # no second error, no traceback: the file is closed
        assert writer.error == f"ENOSPC (No space left on device) writing {path}"
        assert 0 < writer.kept < len(sent) and writer.dropped == len(sent) - writer.kept
        assert writer.kept % 200 == 0  # cut back to a checkpoint
        with can.LogReader(path) as reader:
            got = list(reader)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in sent[:writer.kept]]


def test_the_logger_process_ends_with_one_line_and_exit_1_when_the_disk_fills(
        tmp_path: Path) -> None:
    """``python -m controller log`` on a real udp bus, its BLF on a 64 KiB tmpfs, frames
    sent until it stops. Before: a traceback out of the notifier thread. Now one line
    naming ENOSPC and the file, exit code 1, logger.json (on another disk) names it
    too, and the BLF reads back: the first frames sent, in order."""
    import subprocess
    import sys

    from controller.bus.transport import write_bus_config
    from controller.runtime.records import read_json
    from tests.disk_full import small_disk
    from tests.udp_datagram import udp_settings

    settings = udp_settings()
    conf = write_bus_config(tmp_path / "bus.conf", settings)
    with small_disk(tmp_path / "disk") as disk:
        path, ready = disk / "frames.blf", tmp_path / "ready"
        proc = subprocess.Popen([sys.executable, "-m", "controller", "log", "--out",
                                 str(path), "--summary", str(tmp_path / "logger.json"),
                                 "--ready", str(ready), "--bus-config", str(conf)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        bus = can.Bus(**settings)  # type: ignore[arg-type]
        sent = _frames(6000, time.time())
        try:
            end = time.monotonic() + 60
            while not ready.exists() and proc.poll() is None and time.monotonic() < end:
                time.sleep(0.02)
            for i, msg in enumerate(sent):  # ~900 frames/s, 43 KB/s: full in the 2nd s
                if proc.poll() is not None:
                    break
                bus.send(msg)
                if i % 10 == 9:
                    time.sleep(0.01)
            _out, err = proc.communicate(timeout=30)
        finally:
            bus.shutdown()
            if proc.poll() is None:
                proc.kill()
        lines = err.strip().splitlines()
        assert proc.returncode == 1, err
        assert len(lines) == 1 and lines[0].startswith(
            "python -m controller log: the frame log stopped: ENOSPC (No space left on "
            f"device) writing {path}; ") and "frames kept" in lines[0], err
        summary = read_json(tmp_path / "logger.json")
        assert summary["error"] == f"ENOSPC (No space left on device) writing {path}"
        with can.LogReader(path) as reader:
            got = list(reader)
    assert len(got) == summary["frames_kept"] > 0
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in sent[:len(got)]]


def test_frames_queued_at_the_stop_are_logged_however_little_cpu_the_logger_had(
        tmp_path: Path) -> None:
    """The logger starved to the extreme: SIGSTOPped while 3000 frames are sent, then
    SIGTERM and SIGCONT with no quiet window (``--drain 0``). Every frame sent before the
    stop is in the BLF, in order (before: the notifier thread was stopped with the
    frames it had not read still in the socket's queue; a slow guest lost half of a
    lockstep run's frames that way)."""
    import signal
    import subprocess
    import sys

    from controller.bus.transport import write_bus_config
    from controller.runtime.records import read_json
    from tests.udp_datagram import udp_settings

    settings = udp_settings()
    conf = write_bus_config(tmp_path / "bus.conf", settings)
    path, ready = tmp_path / "frames.blf", tmp_path / "ready"
    proc = subprocess.Popen([sys.executable, "-m", "controller", "log", "--out", str(path),
                             "--summary", str(tmp_path / "logger.json"), "--ready", str(ready),
                             "--bus-config", str(conf), "--drain", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bus = can.Bus(**settings)  # type: ignore[arg-type]
    sent = _frames(3000, time.time())
    try:
        end = time.monotonic() + 60
        while not ready.exists() and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.02)
        assert ready.exists(), proc.stderr.read() if proc.stderr else ""
        time.sleep(0.2)  # the notifier thread is in its recv
        proc.send_signal(signal.SIGSTOP)
        for msg in sent:
            bus.send(msg)
        proc.send_signal(signal.SIGTERM)  # pending while stopped
        proc.send_signal(signal.SIGCONT)
        _out, err = proc.communicate(timeout=60)
    finally:
        bus.shutdown()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    with can.LogReader(path) as reader:
        got = list(reader)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert read_json(tmp_path / "logger.json")["frames"] == len(sent)
