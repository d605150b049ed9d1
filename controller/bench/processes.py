"""The HIL harness' processes: a bus with a frame logger (`Session`) and the node
processes started on it (`Child`), each with its log, ready marker and stop.

Every child gets PR_SET_PDEATHSIG, so none outlives the harness; `-m MODULE` commands
are forked from the preloaded server (`controller.bench.launcher`). A node is stopped by
SIGTERM, then SIGABRT (its faulthandler writes every thread's stack into its log), then
SIGKILL.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from controller.bench.launcher import Launched, launch, module_of, preload_seconds, warm
from controller.bus.transport import (
    RCVBUF_BYTES,
    BusSetup,
    TransportKind,
    open_bus,
    select_transport,
    write_bus_config,
)
from controller.runtime.process import die_with_parent
from controller.runtime.records import read_json

LOG_FILE = "frames.blf"
LOGGER_GRACE_S = 30.0  # the frame logger's time to drain and close its file after SIGTERM
STARTUP_S = 120.0  # a node's time to get ready, at the least (`Session.startup_budget`)
STARTUP_PACE = 10.0  # ... and at least this many times the slowest start-up seen so far


class HilError(RuntimeError):
    """A node crashed or the run timed out (children are stopped)."""


class HilStartError(HilError):
    """A node did not start (the run could not begin)."""


def _preexec() -> None:  # runs in the child between fork and exec
    die_with_parent(signal.SIGKILL)


@dataclass
class Child:
    """One node process: its log file and ready marker."""

    name: str
    proc: subprocess.Popen[bytes] | Launched
    log: Path
    ready: Path
    finishes: bool = False  # may end by itself (exit code 0) before the run does

    def log_tail(self, n: int = 30) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def wait_ready(self, timeout: float) -> float:
        """Wait for the ready marker; the seconds it took."""
        start = time.monotonic()
        end = start + timeout
        while not self.ready.exists():
            if self.proc.poll() is not None:
                raise HilStartError(f"{self.name} exited with {self.proc.returncode} before "
                                    f"it was ready:\n{self.log_tail()}")
            if time.monotonic() > end:
                raise HilStartError(f"{self.name} not ready after {timeout:g} s:\n"
                                    f"{self.log_tail()}")
            time.sleep(0.01)
        return time.monotonic() - start

    def stop(self, grace: float = 5.0) -> int:
        """SIGTERM, wait `grace` s, then SIGABRT (the node's faulthandler writes every
        thread's stack into its log: why it hung) and SIGKILL; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                self.proc.send_signal(signal.SIGABRT)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.proc.wait(2.0)
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def child_env() -> dict[str, str]:
    """The harness' environment without python-can's CAN_* config variables."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Session:
    """A bus with a frame logger; starts node processes on it and stops them all.

    ``with Session(out) as s: s.spawn("controller", [...]); ...``. The calling process
    may join the bus itself (`open_bus`), e.g. a test's fault injector.

    Start-up is paced by the machine: every node gets `startup_budget` s to be ready, at
    least `startup_timeout` and at least `STARTUP_PACE` times the slowest start-up seen
    (the fork server's preload, `launcher.warm`, or a node's), so a slow machine (an
    emulated guest) waits longer instead of failing, and a node that hangs is still
    found.
    """

    def __init__(self, out: Path, transport: TransportKind = "auto", channel: str = "vcan0",
                 log_frames: bool = True, startup_timeout: float = STARTUP_S,
                 logger_grace: float = LOGGER_GRACE_S, fork: bool = True,
                 setup: BusSetup | None = None, frame_log: Path | None = None,
                 logger_nice: int | None = None) -> None:
        self.out = Path(out)
        self.frame_log = Path(frame_log) if frame_log is not None else self.out / LOG_FILE
        self.transport, self.channel = transport, channel
        self.log_frames = log_frames
        self.startup_timeout = startup_timeout
        self.logger_grace = logger_grace
        self.logger_nice = logger_nice  # None: the logger's default
        self.fork = fork
        self.children: list[Child] = []
        self.setup: BusSetup | None = setup  # None: selected on entry
        self.config: Path = self.out / "bus.conf"
        self.logger: Child | None = None
        self.logger_rc: int | None = None  # the frame logger's exit code, once stopped
        self.slowest_ready_s = 0.0

    def startup_budget(self) -> float:
        """Seconds a node may take to be ready (see the class docstring)."""
        slowest = max(self.slowest_ready_s, preload_seconds() if self.fork else 0.0)
        return max(self.startup_timeout, STARTUP_PACE * slowest)

    def __enter__(self) -> Session:
        self.out.mkdir(parents=True, exist_ok=True)
        if self.setup is None:
            self.setup = select_transport(self.transport, self.channel)
        if self.fork:
            try:
                warm()  # the server's preload paces the start-up budget
            except RuntimeError as exc:
                raise HilStartError(str(exc)) from None
        write_bus_config(self.config, self.setup.settings)
        try:
            if self.log_frames:
                nice = [] if self.logger_nice is None else ["--nice", str(self.logger_nice)]
                self.logger = self.spawn("logger", ["-m", "controller", "log", "--out",
                                                    str(self.frame_log), "--summary",
                                                    str(self.out / "logger.json"), *nice])
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def check_logger(self) -> None:
        """After `close`: raise `HilError` unless the frame logger exited cleanly."""
        if self.logger is None or self.logger_rc == 0:
            return
        error = logger_error(self.out)
        if error is not None:
            raise HilError(f"the frame log stopped: {error}")
        how = (f"killed after the {self.logger_grace:g} s stop grace"
               if self.logger_rc in (-signal.SIGKILL, -signal.SIGABRT)
               else f"exit code {self.logger_rc}")
        raise HilError(f"the frame logger did not finish ({how}): {self.frame_log} may "
                       f"be incomplete\n{self.logger.log_tail()}")

    def bus_args(self) -> list[str]:
        return ["--bus-config", str(self.config)]

    def open_bus(self, rcvbuf: int | None = RCVBUF_BYTES):  # -> can.BusABC
        """A bus client in this process on the session's bus."""
        return open_bus(rcvbuf=rcvbuf, config=self.config)

    def spawn(self, name: str, args: Sequence[str], wait_ready: bool = True,
              bus: bool = True, finishes: bool = False) -> Child:
        """Start ``python ARGS [--bus-config bus.conf] --ready FILE`` with output to NAME.log
        (``-m MODULE`` commands forked from the preloaded server, `launcher`, unless the
        session was made with ``fork=False``)."""
        ready = self.out / f".{name}.ready"
        ready.unlink(missing_ok=True)
        log = self.out / f"{name}.log"
        argv = [*args, *(self.bus_args() if bus else []), "--ready", str(ready)]
        proc: subprocess.Popen[bytes] | Launched
        if self.fork and module_of(argv) is not None:
            proc = launch(argv, log, child_env())
        else:
            with open(log, "wb") as fh:
                proc = subprocess.Popen([sys.executable, *argv], stdin=subprocess.DEVNULL,
                                        stdout=fh, stderr=subprocess.STDOUT, env=child_env(),
                                        preexec_fn=_preexec)
        child = Child(name, proc, log, ready, finishes)
        self.children.append(child)
        if wait_ready:
            took = child.wait_ready(self.startup_budget())
            self.slowest_ready_s = max(self.slowest_ready_s, took)
        return child

    def close(self) -> None:
        """Stop every node (the logger last, after it has drained the bus)."""
        nodes = [c for c in self.children if c is not self.logger]
        for child in nodes:
            child.stop()
        if self.logger is not None:
            self.logger_rc = self.logger.stop(grace=self.logger_grace)
        for child in self.children:
            if child.proc.poll() is None:  # pragma: no cover - stop() kills
                child.proc.kill()
                child.proc.wait()
            child.ready.unlink(missing_ok=True)


def record_errors(out: Path) -> dict[str, str]:
    """Node -> why its record stopped (``ENOSPC (...) writing FILE``), from the nodes'
    summaries in `out` (those that wrote one and named an error); ``logger``: the frame
    log's."""
    errors = {}
    for node, key in (("drive", "record_error"), ("controller", "record_error"),
                      ("logger", "error")):
        try:
            error = read_json(out / f"{node}.json").get(key)
        except (OSError, ValueError, AttributeError):
            continue
        if error:
            errors[node] = str(error)
    return errors


def logger_error(out: Path) -> str | None:
    """Why the frame log stopped (logger.json's ``error``), or None."""
    return record_errors(out).get("logger")
