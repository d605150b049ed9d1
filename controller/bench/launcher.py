"""Node processes forked from a preloaded server instead of started cold.

A node process (``python -m controller run``, ``python -m plant_emulator``, the frame
logger, the injector, a sentinel) spends most of its start-up importing numpy,
python-can, cantools and canopen: about 1.5 s on this project's 2-core machine, and
16-30 times that in the TCG guest that carries vcan0 (tools/vcan_vm.py), where it was
most of the HIL suite's time. `launch` hands the command line to a server process
(``python -m controller.bench.launcher``, one per harness process) that imported
`PRELOAD` once and forks a child per node: a real, separate process with its own pid,
memory, bus socket, signals and exit code, running the module's ``__main__`` with the
given argv, environment and log file as ``python -m MODULE ARGS`` would, in about 0.1 s.
(Variables read at interpreter start-up, such as PYTHONPATH, are the server's: the
harness gives its children its own environment.)

`PRELOAD` holds what the node processes share and nothing of the plant emulator, scipy
or matplotlib, so a controller node forked from it loads only what would run on a
target; the drive node imports its plant after the fork.

The server is single-threaded: it reads one JSON request per line on stdin, forks,
answers ``{"pid": N}`` on stdout, and reports each child's end as ``{"exit": N, "rc":
RC}`` (negative RC: killed by that signal, as `subprocess` says). It exits when its
stdin closes (the harness is gone), and every child dies with it (PR_SET_PDEATHSIG), so
no node outlives its harness. `Launched` is the subset of `subprocess.Popen` the harness
uses (pid, poll, wait, send_signal, kill, returncode).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import runpy
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from controller.runtime.process import die_with_parent

#: What the server imports once: the node processes' heavy common part (no plant code).
PRELOAD = ("numpy", "can", "cantools", "canopen", "controller.cli.nodes", "controller.cli.run",
           "controller.cli.log", "controller.cli.inject", "controller.cli.sentinel",
           "controller.node", "controller.drives.cia402", "controller.drives.canopen_setup")
WARM_TIMEOUT_S = 1800.0  # only a server that hangs takes this long to preload
REAP_S = 0.05  # the server looks for ended children this often


class LaunchError(RuntimeError):
    """The server did not start, or stopped answering."""


def module_of(argv: Sequence[str]) -> tuple[str, list[str]] | None:
    """(module, args) of a ``-m MODULE ARGS...`` command line, else None."""
    if len(argv) >= 2 and argv[0] == "-m":
        return argv[1], list(argv[2:])
    return None


# ------------------------------------------------------------------ the server


def _child(module: str, args: list[str], log: str, env: dict[str, str]) -> int:
    """In the forked child: stdio on `log` (stdin /dev/null), `env`, ``python -m``."""
    die_with_parent(signal.SIGKILL)
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    null = os.open(os.devnull, os.O_RDONLY)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(null, 0)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the child's own stdio
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    os.environ.clear()
    os.environ.update(env)
    sys.argv = [module, *args]
    code = 0
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:  # what the interpreter would print and exit 1 for
        import traceback

        traceback.print_exc()
        code = 1
    with contextlib.suppress(Exception):
        sys.stdout.flush()
        sys.stderr.flush()
    return code


def _rc(status: int) -> int:
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def serve(requests: IO[str], replies: IO[str]) -> None:
    """The server loop (see the module docstring)."""
    def say(obj: dict[str, int]) -> None:
        replies.write(json.dumps(obj) + "\n")
        replies.flush()

    fd = requests.fileno()
    pending = b""
    while True:
        ready, _, _ = select.select([fd], [], [], REAP_S)
        while True:  # reap every ended child
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            say({"exit": pid, "rc": _rc(status)})
        if not ready:
            continue
        chunk = os.read(fd, 65536)
        if not chunk:
            return  # the harness is gone
        pending += chunk
        *lines, pending = pending.split(b"\n")
        for line in lines:
            req = json.loads(line)
            pid = os.fork()
            if pid == 0:
                os._exit(_child(req["module"], req["args"], req["log"], req["env"]))
            say({"pid": pid})


def main() -> int:
    """``python -m controller.bench.launcher``: preload, say ``{"ready": 1}``, serve."""
    die_with_parent(signal.SIGKILL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the harness stops it by closing stdin
    for name in PRELOAD:
        importlib.import_module(name)
    sys.stdout.write(json.dumps({"ready": 1}) + "\n")
    sys.stdout.flush()
    serve(sys.stdin, sys.stdout)
    return 0


# ------------------------------------------------------------------ the harness side


class _Server:
    """The harness' handle on its server: requests out, pids and exit codes in."""

    def __init__(self) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "controller.bench.launcher"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, env=env, preexec_fn=_dies_with_us)
        self.lock = threading.Condition()
        self.ready = False
        self.pids: list[int] = []
        self.codes: dict[int, int] = {}
        self.gone = False
        self.reader = threading.Thread(target=self._read, name="launcher", daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self.lock:
                if "ready" in msg:
                    self.ready = True
                elif "pid" in msg:
                    self.pids.append(msg["pid"])
                else:
                    self.codes[msg["exit"]] = msg["rc"]
                self.lock.notify_all()
        with self.lock:
            self.gone = True
            self.lock.notify_all()

    def wait_ready(self, timeout: float) -> None:
        with self.lock:
            if not self.lock.wait_for(lambda: self.ready or self.gone, timeout):
                raise LaunchError(f"the preloaded fork server was not up after {timeout:g} s")
            if not self.ready:
                raise LaunchError(f"the preloaded fork server exited "
                                  f"({self.proc.poll()}) before it was up")

    def start(self, module: str, args: list[str], log: Path, env: Mapping[str, str]) -> int:
        req = {"module": module, "args": args, "log": str(log), "env": dict(env)}
        with self.lock:
            n = len(self.pids)
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.write(json.dumps(req) + "\n")
                self.proc.stdin.flush()
            except OSError as exc:
                raise LaunchError(f"the preloaded fork server is gone: {exc}") from exc
            if not self.lock.wait_for(lambda: len(self.pids) > n or self.gone, 60.0) \
                    or len(self.pids) <= n:
                raise LaunchError("the preloaded fork server did not fork the node")
            return self.pids[n]

    def returncode(self, pid: int, timeout: float | None = 0.0) -> int | None:
        with self.lock:
            self.lock.wait_for(lambda: pid in self.codes or self.gone, timeout)
            if pid not in self.codes and self.gone:
                return -signal.SIGKILL  # the server died: PR_SET_PDEATHSIG killed the child
            return self.codes.get(pid)


def _dies_with_us() -> None:
    die_with_parent(signal.SIGKILL)


_server: _Server | None = None
_preload_s = 0.0


def warm() -> float:
    """Start the server and wait until it has preloaded; returns how long that took
    (this machine's pace at importing a node: about 2 s on the host, minutes under TCG),
    0 once it is running. `LaunchError` if it does not come up."""
    global _server, _preload_s
    if _server is not None and not _server.gone:
        return 0.0
    t0 = time.monotonic()
    _server = _Server()
    _server.wait_ready(WARM_TIMEOUT_S)
    _preload_s = time.monotonic() - t0
    return _preload_s


def preload_seconds() -> float:
    """How long the server took to preload (0 before `warm`)."""
    return _preload_s


class Launched:
    """A forked node process, as much of `subprocess.Popen` as the harness uses."""

    def __init__(self, server: _Server, pid: int, args: Sequence[str]) -> None:
        self._server = server
        self.args = list(args)
        self.pid = pid

    @property
    def returncode(self) -> int | None:
        return self._server.returncode(self.pid)

    def poll(self) -> int | None:
        return self._server.returncode(self.pid)

    def wait(self, timeout: float | None = None) -> int:
        rc = self._server.returncode(self.pid, timeout)
        if rc is None:
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        return rc

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signum)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def launch(argv: Sequence[str], log: Path, env: Mapping[str, str]) -> Launched:
    """Start ``python -m MODULE ARGS`` (`argv` without the interpreter) forked from the
    preloaded server (started on first use), its output into `log`."""
    found = module_of(argv)
    if found is None:
        raise ValueError(f"launch runs `-m MODULE ...` command lines, not {list(argv)}")
    warm()
    assert _server is not None
    module, args = found
    return Launched(_server, _server.start(module, args, log, env), [sys.executable, *argv])


if __name__ == "__main__":
    sys.exit(main())
