"""The frame logger process of the harness: every frame on the bus into a python-can log
file (BLF, ASC, ...), until SIGTERM, then until the bus has been quiet for `drain_s`
(counted from the stop at the earliest).

A BLF file is checkpointed every `CHECKPOINT_S`: the frames buffered so far go out as a
container and the file header is rewritten with the real start time, the frame count and
the size, so the file reads back with `can.LogReader` even after the logger is killed,
missing at most the frames of the last second.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can

from controller.runtime.process import cpu_times
from controller.runtime.records import atomic_write_text, write_json


@dataclass(frozen=True)
class LoggerSummary:
    """logger.json: frames written to the log file."""

    node: str
    frames: int
    file: str
    cpu_user_s: float
    cpu_sys_s: float
    wall_s: float


CHECKPOINT_S = 1.0


class CheckpointedBLFWriter(can.BLFWriter):
    """python-can's BLF writer whose file is complete at every `checkpoint`."""

    def __init__(self, path: Path, **kwargs: object) -> None:
        super().__init__(path, **kwargs)  # type: ignore[arg-type]
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            super().on_message_received(msg)

    def checkpoint(self) -> None:
        """Write the buffered frames as containers and rewrite the header in place."""
        with self._lock:
            if self.file.closed:
                return
            while self._buffer_size > 0:
                self._flush()
            end = self.file.tell()
            self.file.seek(0)
            self._write_header(end)
            self.file.seek(end)
            self.file.flush()

    def stop(self) -> None:
        with self._lock:
            super().stop()


def open_writer(out: Path) -> can.Listener:
    """The log file's writer: checkpointed BLF (uncompressed: no CPU bursts), else the
    python-can writer its suffix names."""
    if out.suffix == ".blf":
        return CheckpointedBLFWriter(out, compression_level=0)
    return can.Logger(out)


class LoggerError(RuntimeError):
    """The logger's notifier thread failed (the log file may be incomplete)."""


def log_frames(bus: can.BusABC, out: Path, summary: Path | None = None,
               ready: Path | None = None, drain_s: float = 0.3) -> LoggerSummary:
    """Log every frame (a `can.Notifier` feeding `can.Logger`) until SIGTERM / SIGINT, then
    until the bus was quiet for `drain_s`; the writer is stopped (BLF: last container and
    header flushed) and the bus shut down however it ends."""
    os.nice(10)  # the nodes' deadlines come first; a deep receive buffer absorbs the lag
    writer = open_writer(out)
    counts = {"frames": 0}
    last = [time.monotonic()]

    def count(_msg: can.Message) -> None:
        counts["frames"] += 1
        last[0] = time.monotonic()

    started = time.monotonic()
    # The handler only sets a flag: threading.Event.set() from a signal handler deadlocks
    # when the signal lands while the main thread holds the event's lock in wait() (a
    # logger hung that way, silent, until the harness killed it).
    stopping: list[int] = []
    signal.signal(signal.SIGTERM, lambda signum, _frame: stopping.append(signum))
    signal.signal(signal.SIGINT, lambda signum, _frame: stopping.append(signum))
    notifier = can.Notifier(bus, [writer, count], timeout=0.05)
    try:
        if ready:
            atomic_write_text(ready, "ready\n")
        checkpoint = getattr(writer, "checkpoint", None)
        next_checkpoint = time.monotonic() + CHECKPOINT_S
        while not stopping:
            time.sleep(0.1)
            if notifier.exception is not None:
                break
            if checkpoint is not None and time.monotonic() >= next_checkpoint:
                checkpoint()
                next_checkpoint = time.monotonic() + CHECKPOINT_S
        # Quiet for drain_s counted from the stop at the earliest: the notifier thread may
        # still hold queued frames it had no CPU for while the nodes were finishing.
        last[0] = max(last[0], time.monotonic())
        while time.monotonic() - last[0] < drain_s:  # until the bus has been quiet
            time.sleep(0.05)
    finally:
        notifier.stop()  # stops the writer too: flushes the last BLF container, the header
        bus.shutdown()
    user, sys_ = cpu_times()
    result = LoggerSummary("logger", counts["frames"], str(out), user, sys_,
                           time.monotonic() - started)
    if summary:
        write_json(summary, result)
    if notifier.exception is not None:
        raise LoggerError(str(notifier.exception))
    return result
