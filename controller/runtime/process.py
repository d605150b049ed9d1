"""What both HIL node processes (drive emulator, controller) do around their loop:
process tuning (timer slack, CPU affinity, SCHED_FIFO, death with the parent), signals
(SIGTERM/SIGINT stop, SIGUSR1 re-arm), the ready file, and writing records and summary
however the loop ended. Standard library only."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import resource
import signal
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

from controller.runtime import realtime
from controller.runtime.records import OutputError, atomic_write_text, check_writable

log = logging.getLogger(__name__)

PR_SET_TIMERSLACK = 29
PR_SET_PDEATHSIG = 1


def _prctl(option: int, arg: int) -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(option, ctypes.c_ulong(arg), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_timer_slack(ns: int = 1) -> bool:
    """Shrink this thread's timer slack (Linux default 50 us) so sleeps end on time."""
    return _prctl(PR_SET_TIMERSLACK, ns)


def die_with_parent(signum: int) -> bool:
    """Ask the kernel to send `signum` to this process when its parent exits (Linux)."""
    return _prctl(PR_SET_PDEATHSIG, signum)




class Stop(BaseException):
    """Raised by the SIGTERM / SIGINT handler to end the loop (records still written).

    A BaseException, as KeyboardInterrupt is: the signal lands wherever the node is, often
    inside a library call, and python-can wraps every Exception of its udp receive in
    CanOperationError ("could not unpack received message"): CI once saw the drive count
    its SIGTERM as a receive error, run on, and get killed with its record unfinished."""


class Closable(Protocol):
    def shutdown(self) -> None: ...


class NodeLoop(Protocol):
    """What `run_node` drives: a node process' loop and its outputs."""

    def warm_up(self) -> None: ...
    def open_record(self, path: Path | None) -> None: ...
    def run(self) -> None: ...
    def finish(self, summary: Path | None) -> None: ...
    def exit_code(self) -> int: ...


def tune_process(cpu: Sequence[int] | None = None, rt_priority: int | None = 0,
                 lockstep: bool = False, who: str = "node") -> realtime.Realtime:
    """Best effort: timer slack 1 ns, CPU affinity, then SCHED_FIFO and locked memory as
    `controller.runtime.realtime` decides for `rt_priority` (None: auto) and the mode; one
    log line says what was got (a warning when it is not what was asked, and why)."""
    set_timer_slack(1)
    if cpu:
        try:
            os.sched_setaffinity(0, set(cpu))
        except OSError as exc:
            log.warning("cannot set CPU affinity %s: %s", cpu, exc)
    got = realtime.apply(realtime.plan(rt_priority, lockstep, realtime.Privileges.of_process()))
    (log.warning if got.why else log.info)("%s", got.line(who))
    return got


def install_signal_handlers(on_rearm: Callable[[], None]) -> None:
    """SIGTERM / SIGINT raise `Stop` once (then are ignored); SIGUSR1 calls `on_rearm`."""

    def stop(signum: int, _frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        raise Stop(signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGUSR1, lambda _signum, _frame: on_rearm())


def run_node(node: NodeLoop, bus: Closable, on_rearm: Callable[[], None],
             ready: Path | None, record: Path | None, summary: Path | None,
             cpu: Sequence[int] | None = None, rt_priority: int | None = 0,
             lockstep: bool = False, who: str = "node") -> int:
    """Tune (`tune_process`: `rt_priority` None is auto), install signals, warm up, open
    the streamed record, announce readiness, run; however the loop ends, finish the
    record and the summary and close the bus. Returns the node's exit code (0: ran, 1:
    ran but faulted). `OutputError` (nothing has run, the bus closed) if the record or
    the summary cannot be written."""
    try:
        check_writable(record, "--log")
        check_writable(summary, "--summary")
    except OutputError:
        bus.shutdown()
        raise
    tune_process(cpu, rt_priority, lockstep, who)
    install_signal_handlers(on_rearm)
    node.warm_up()
    try:
        node.open_record(record)
    except OSError as exc:
        bus.shutdown()
        raise OutputError(f"--log {record}: cannot write it: {exc.strerror or exc}") from None
    try:
        if ready:  # "ready PID": a harness may signal the node by it
            atomic_write_text(ready, f"ready {os.getpid()}\n")
        node.run()
    finally:
        try:
            node.finish(summary)
        finally:
            bus.shutdown()
    return node.exit_code()


def cpu_times() -> tuple[float, float]:
    """(user, system) CPU seconds of this process so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime, usage.ru_stime
