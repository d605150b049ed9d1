"""The frame logger process of the harness: every frame on the bus into a python-can log
file (BLF, ASC, ...), until SIGTERM, then until the bus has been quiet for `drain_s`
(counted from the stop at the earliest).

A BLF file is checkpointed every `CHECKPOINT_S`: the frames buffered so far go out as a
container and the file header is rewritten with the real start time, the frame count and
the size, so the file reads back with `can.LogReader` even after the logger is killed,
missing at most the frames of the last second.

At the stop, every frame already queued in the socket's receive buffer is logged
before the file closes (read without waiting, however little CPU the logger had while
the nodes ran): what was sent before the nodes stopped is in the log, on a slow machine
too, not only what the notifier thread had read when the bus went quiet.

A write that fails (ENOSPC: the disk full, EIO, ...) ends the logger, named: the file is
cut back to its last checkpoint (it reads back with `can.LogReader`, every frame up to
then), one line on stderr and `error` in logger.json name the errno and the file, and the
exit code is 1; the harness stops the run then (`controller.bench.hil.supervise`).
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import signal
import threading
import time
from collections.abc import Callable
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
    error: str | None = None  # the log stopped: ``ENOSPC (...) writing FILE``
    frames_kept: int | None = None  # BLF: frames in the file as it stands (None: all)


CHECKPOINT_S = 1.0


def write_error(exc: OSError, path: str | os.PathLike[str]) -> str:
    """``ENOSPC (No space left on device) writing PATH``: the errno's name, its text and
    the file (as the records writer names it, `controller.runtime.records`)."""
    name = errno.errorcode.get(exc.errno or 0, f"errno {exc.errno}")
    return f"{name} ({exc.strerror or exc}) writing {path}"


class _WholeWrites(io.FileIO):
    """An unbuffered file whose `write` writes all of its bytes or raises (a short write
    on a filling disk is retried, so the next one raises ENOSPC): no bytes held in a
    buffer that a later flush would try again."""

    def write(self, data) -> int:  # type: ignore[no-untyped-def, override]
        view = memoryview(data).cast("B")
        done = 0
        while done < len(view):
            done += super().write(view[done:]) or 0
        return done


class CheckpointedBLFWriter(can.BLFWriter):
    """python-can's BLF writer whose file is complete at every `checkpoint`, and cut back
    to the last one when a write fails (`error` names it; later frames are counted in
    `dropped`, not written)."""

    def __init__(self, path: Path, **kwargs: object) -> None:
        self.path = Path(path)
        self.error: str | None = None
        self.dropped = 0
        self.kept = 0  # frames in the file up to its last checkpoint
        self._lock = threading.Lock()
        fh = _WholeWrites(self.path, "w")
        try:
            super().__init__(fh, **kwargs)  # type: ignore[arg-type]
        except OSError as exc:  # the header did not fit: nothing to keep
            fh.close()
            raise OSError(exc.errno, write_error(exc, self.path)) from None
        self._good = self.file.tell()  # the header alone: an empty log

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if self.error is not None:
                self.dropped += 1
                return
            try:
                super().on_message_received(msg)
            except OSError as exc:
                self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        """Name the error, cut the file back to its last checkpoint (header and frames
        consistent there), drop what was buffered."""
        self.error = write_error(exc, self.path)
        self.dropped += self.object_count - self.kept
        self._buffer, self._buffer_size = [], 0
        with contextlib.suppress(OSError):
            os.ftruncate(self.file.fileno(), self._good)

    def checkpoint(self) -> None:
        """Write the buffered frames as containers and rewrite the header in place."""
        with self._lock:
            if self.file.closed or self.error is not None:
                return
            try:
                while self._buffer_size > 0:
                    self._flush()
                end = self.file.tell()
                self.file.seek(0)
                self._write_header(end)
                self.file.seek(end)
            except OSError as exc:
                self._failed(exc)
                return
            self._good, self.kept = end, self.object_count

    def stop(self) -> None:
        with self._lock:
            if self.error is None:
                try:
                    super().stop()
                except OSError as exc:
                    self._failed(exc)
                else:
                    self.kept = self.object_count
                    return
            self.file.close()


def open_writer(out: Path) -> can.Listener:
    """The log file's writer: checkpointed BLF (uncompressed: no CPU bursts), else the
    python-can writer its suffix names."""
    if out.suffix == ".blf":
        return CheckpointedBLFWriter(out, compression_level=0)
    return can.Logger(out)


class LoggerError(RuntimeError):
    """The logger's notifier thread failed, or its file stopped (the message names it)."""


class LoggerStartError(LoggerError):
    """The log file could not be opened: nothing was logged."""


class _Forward(can.Listener):
    """Hands frames to `to`; the notifier's stop leaves `to` open (the queue is drained
    into it after the notifier thread has ended)."""

    def __init__(self, writer: can.Listener, count: Callable[[can.Message], None]) -> None:
        self.writer, self.count = writer, count

    def on_message_received(self, msg: can.Message) -> None:
        self.writer.on_message_received(msg)
        self.count(msg)

    def stop(self) -> None:
        pass


def drain_queue(bus: can.BusABC, listener: can.Listener, most: int = 1 << 24) -> int:
    """Feed `listener` every frame the bus has queued, without waiting; how many."""
    n = 0
    while n < most and (msg := bus.recv(timeout=0)) is not None:
        listener.on_message_received(msg)
        n += 1
    return n


#: The logger's niceness by default: in real time the nodes' deadlines come first and a
#: deep receive buffer absorbs its lag (lockstep has no deadlines: the harness gives 0).
LOGGER_NICE = 10


def log_frames(bus: can.BusABC, out: Path, summary: Path | None = None,
               ready: Path | None = None, drain_s: float = 0.3,
               nice: int = LOGGER_NICE) -> LoggerSummary:
    """Log every frame (a `can.Notifier` feeding `can.Logger`) until SIGTERM / SIGINT, then
    until the bus was quiet for `drain_s`, then what is still queued; the writer is stopped
    (BLF: last container and header flushed) and the bus shut down however it ends."""
    if nice:
        os.nice(nice)
    try:
        writer = open_writer(out)
    except OSError as exc:
        bus.shutdown()
        raise LoggerStartError(str(exc) if str(out) in str(exc) else write_error(exc, out)
                               ) from None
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
    forward = _Forward(writer, count)
    notifier = can.Notifier(bus, [forward], timeout=0.05)
    try:
        if ready:
            atomic_write_text(ready, "ready\n")
        checkpoint = getattr(writer, "checkpoint", None)
        next_checkpoint = time.monotonic() + CHECKPOINT_S
        while not stopping:
            time.sleep(0.1)
            if notifier.exception is not None or getattr(writer, "error", None):
                break
            if checkpoint is not None and time.monotonic() >= next_checkpoint:
                checkpoint()
                next_checkpoint = time.monotonic() + CHECKPOINT_S
        # Quiet for drain_s counted from the stop at the earliest: the notifier thread may
        # still hold queued frames it had no CPU for while the nodes were finishing.
        last[0] = max(last[0], time.monotonic())
        while time.monotonic() - last[0] < drain_s and not getattr(writer, "error", None):
            time.sleep(0.05)  # until the bus has been quiet (a stopped log: at once)
    finally:
        notifier.stop()
        try:
            if notifier.exception is None and not getattr(writer, "error", None):
                drain_queue(bus, forward)
        finally:
            writer.stop()  # flushes the last BLF container and the header
            bus.shutdown()
    user, sys_ = cpu_times()
    exc = notifier.exception
    error = getattr(writer, "error", None) or (
        write_error(exc, out) if isinstance(exc, OSError) else None)
    result = LoggerSummary("logger", counts["frames"], str(out), user, sys_,
                           time.monotonic() - started, error, getattr(writer, "kept", None))
    if summary:
        try:
            write_json(summary, result)
        except OSError as why:  # on the same full disk: the error line still names both
            error = f"{error or 'frames logged'}; the summary not written: " \
                    f"{write_error(why, summary)}"
    if error is not None:
        kept = f"; {result.frames_kept} frames kept, read back to the last checkpoint" \
            if result.frames_kept is not None else ""
        raise LoggerError(f"the frame log stopped: {error}{kept}")
    if exc is not None:
        raise LoggerError(str(exc))
    return result
