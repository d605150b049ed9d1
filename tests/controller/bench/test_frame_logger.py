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
