"""The frame logger process of the harness: every frame on the bus into a python-can log
file (BLF, ASC, ...), until SIGTERM, then until the bus has been quiet for `drain_s`."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import can

from controller.bench.summary import LoggerSummary
from controller.bus.report import cpu_times
from controller.runtime.records import atomic_write_text, write_json


class LoggerError(RuntimeError):
    """The logger's notifier thread failed (the log file may be incomplete)."""


def log_frames(bus: can.BusABC, out: Path, summary: Path | None = None,
               ready: Path | None = None, drain_s: float = 0.3) -> LoggerSummary:
    """Log every frame (a `can.Notifier` feeding `can.Logger`) until SIGTERM / SIGINT, then
    until the bus was quiet for `drain_s`; the writer is stopped (BLF: last container and
    header flushed) and the bus shut down however it ends."""
    os.nice(10)  # the nodes' deadlines come first; a deep receive buffer absorbs the lag
    kwargs = {"compression_level": 0} if out.suffix == ".blf" else {}  # no CPU bursts
    writer = can.Logger(out, **kwargs)
    counts = {"frames": 0}
    last = [time.monotonic()]

    def count(_msg: can.Message) -> None:
        counts["frames"] += 1
        last[0] = time.monotonic()

    started = time.monotonic()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    notifier = can.Notifier(bus, [writer, count], timeout=0.05)
    try:
        if ready:
            atomic_write_text(ready, "ready\n")
        while not stop.wait(0.2):
            if notifier.exception is not None:
                break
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
