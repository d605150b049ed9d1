"""The HIL harness: plant emulator, controller and a frame logger as processes on one bus.

``friction-hil hil --task step --controller static --duration 10 --mode realtime --out DIR``
(or `run_hil`): picks the transport (`controller.bus.transport.select_transport`:
vcan0, else udp_multicast on lo in a private network namespace), writes a python-can
config file for it, starts the frame logger (``python -m controller log``: a
`can.Notifier` feeding `can.Logger`, i.e. a `can.BLFWriter`), the controller (``python -m controller
run``) and the drive (``python -m plant_emulator``), runs the scenario, stops them (SIGTERM,
then SIGKILL; every child also gets PR_SET_PDEATHSIG so none outlives the harness) and
writes into DIR:

- ``frames.blf``: every frame on the bus (read back with ``can.LogReader``),
- ``timing.csv``: per cycle lateness, compute, turnaround and round-trip times,
- ``trace.csv`` / ``trace.png`` / ``summary.json``: as ``friction-hil simulate`` writes
  them (the trace gains x_meas, v_meas, u_applied); the summary adds deadline misses,
  turnaround / compute / wake-up lateness percentiles, frames lost and rejected per
  node, CPU per node and bus load,
- ``drive.csv`` / ``controller.csv`` / ``*.json`` / ``*.log``: each node's own record,
  summary and log; ``drive.options.json`` / ``controller.options.json``: the options
  each node was started with (``--config-json``, `controller.runtime.node_options`).

`offline_replay` runs the offline bench with the CAN wire model and the drive's record of
which command it applied, which reproduces a run bit for bit (a lockstep run needs no
record: every tick applies its own command).

The pieces: `controller.bench.processes` (the session and its node processes),
`controller.bench.profiles` (the run's configuration, the nodes' command lines and what
differs per drive profile), `controller.bench.hil_results` (the records read back into
results); this module runs and supervises the nodes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from controller.bench.hil_results import (
    HilResult,
    collect,
    read_summary,
    sentinel_files,
)
from controller.bench.processes import (
    LOGGER_GRACE_S,
    Child,
    HilError,
    Session,
    logger_error,
    record_errors,
)
from controller.bench.profiles import HilConfig, controller_args, drive_args
from controller.bench.stall_sentinel import MAX_CPUS, PRIORITY, SentinelConfig
from controller.bus.transport import BusSetup, select_transport
from controller.node import ControllerSummary
from controller.runtime import realtime
from controller.runtime.records import write_json

INJECTED_FILE = "injected.csv"
#: Seconds the injector gets, once the loop is over, to read the cycles still queued for
#: it and send the rounds due after them (a round every few cycles, `fault_injector`).
INJECTOR_DRAIN_S = 5.0
#: The nodes' options (``--config-json``, `controller.runtime.node_options`).
CONTROLLER_OPTIONS, DRIVE_OPTIONS = "controller.options.json", "drive.options.json"


def sentinel_plan(cfg: HilConfig) -> tuple[list[int], str]:
    """CPUs to watch with a stall sentinel each, or ([], why none can attribute)."""
    if cfg.mode != "realtime":
        return [], "lockstep: no deadlines"
    if not cfg.sentinel:
        return [], "no stall sentinels (--no-sentinel)"
    top = realtime.plan(PRIORITY, False, realtime.Privileges.of_process())
    if top.priority != PRIORITY:
        return [], f"a sentinel cannot outrank the nodes ({top.why_not_fifo})"
    nodes = realtime.DEFAULT_PRIORITY if cfg.rt_priority is None else cfg.rt_priority
    if nodes >= PRIORITY:
        return [], f"nodes at SCHED_FIFO {nodes}: no priority above them"
    n_cpu = os.cpu_count() or 1
    cpus = sorted({0, n_cpu - 1}) if cfg.pin_cpus and n_cpu > 1 else sorted(
        os.sched_getaffinity(0))
    if len(cpus) > MAX_CPUS:
        return [], f"{len(cpus)} CPUs: more than {MAX_CPUS} sentinels; pin the nodes"
    return cpus, ""


#: Files a run writes into its folder (glob patterns); an earlier run's are removed first.
RUN_FILES = ("frames.blf", "timing.csv", "trace.csv", "trace.png", "summary.json",
             "bus.conf", "drive.csv", "controller.csv", "*.csv.part", "drive.json",
             "controller.json", "logger.json", "*.log", INJECTED_FILE, "sentinel-cpu*.csv",
             "sentinel-cpu*.json", ".*.ready", "*.options.json")
SUPERVISE_S = 0.1  # the harness looks at every child this often (a death is seen in 0.1 s)
DRIVE_END_GRACE_S = 10.0  # after the controller's last tick, for the drive to finish


class HilStopped(HilError):
    """The harness was stopped by SIGTERM / SIGINT (every node stopped; `run_hil` adds
    whether each finished its files)."""


def clear_run_files(out: Path) -> list[Path]:
    """Remove the files an earlier run left in `out` (only the names a run writes)."""
    removed = []
    for pattern in RUN_FILES:
        for path in out.glob(pattern):
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


@contextlib.contextmanager
def stopped_by_signals() -> Iterator[None]:
    """SIGTERM / SIGINT raise `HilStopped` in the main thread (so the session stops its
    nodes and they finish their files); the previous handlers are restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, _frame: object) -> None:
        raise HilStopped(f"stopped by {signal.Signals(signum).name}")

    old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _controller_finished(out: Path, n_ticks: int) -> bool:
    """The controller wrote its summary after answering the last tick."""
    try:
        s = read_summary(out / "controller.json", ControllerSummary)
    except (OSError, ValueError):
        return False
    return isinstance(s, ControllerSummary) and s.last_tick is not None and \
        s.last_tick >= n_ticks - 1


def supervise(sess: Session, cfg: HilConfig, drive: Child, ctrl: Child,
              progress: Callable[[float], None] | None = None) -> None:
    """Wait for the drive to finish its run, watching every child all along: a node that
    dies (or ends before its time) stops the run within `SUPERVISE_S`, named."""
    n = cfg.scenario.n_steps
    end = time.monotonic() + cfg.wall_timeout
    ctrl_done_at: float | None = None
    rows = RowCounter(sess.out / "drive.csv.part")
    next_progress = 0.0
    while drive.proc.poll() is None:
        now = time.monotonic()
        if now > end:
            raise HilError(f"drive still running after {cfg.wall_timeout:g} s; stopped all "
                           f"nodes\n{drive.log_tail()}")
        for child in sess.children:
            rc = child.proc.poll()
            if rc is None or child is drive or (child.finishes and rc == 0):
                continue
            if child is ctrl and rc in (0, 1) and (ctrl_done_at is not None or
                                                   cfg.profile.controller_ends_session or
                                                   _controller_finished(sess.out, n)):
                # answered the last tick (or, CiA 402, ended its session: the drive's NMT
                # pre-operational ends the drive's run too)
                ctrl_done_at = ctrl_done_at or now  # answered the last tick: drive ends next
                continue
            what = "exited" if rc >= 0 else f"was killed by {signal.Signals(-rc).name}"
            if child is ctrl:
                _await_safe_stop(drive, cfg)
            if child is sess.logger and (error := logger_error(sess.out)) is not None:
                raise HilError(f"the frame log stopped: {error}; stopped the run (both "
                               "nodes at zero force)")
            raise HilError(f"{child.name} {what} (exit code {rc}) while the drive was still "
                           f"running; stopped the run\n{child.log_tail()}")
        if ctrl_done_at is not None and now - ctrl_done_at > DRIVE_END_GRACE_S:
            raise HilError(f"the drive did not finish within {DRIVE_END_GRACE_S:g} s of the "
                           f"controller's last tick\n{drive.log_tail()}")
        if progress is not None and now >= next_progress:
            progress(min(1.0, rows.count() / n))
            next_progress = now + 0.5
        time.sleep(SUPERVISE_S)
    if drive.proc.returncode not in (0, 1):  # 1: ran, but went to safe torque off
        raise HilError(f"drive exited with {drive.proc.returncode}:\n{drive.log_tail()}")


def _await_safe_stop(drive: Child, cfg: HilConfig) -> None:
    """After the controller died: give the drive its command timeout (plus two periods;
    CiA 402: the master's heartbeat timeout) to go safe, at most 1 s in all, before the
    run is stopped."""
    timeout, marker = cfg.profile.safe_stop_s(cfg), cfg.profile.safe_stop_marker
    end = time.monotonic() + min(1.0 - SUPERVISE_S, timeout)
    while time.monotonic() < end and drive.proc.poll() is None:
        try:
            if marker in drive.log.read_text(errors="replace"):
                return
        except OSError:
            pass
        time.sleep(0.02)


class RowCounter:
    """Rows a node has streamed to its record so far (read incrementally)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset, self.lines = path, 0, 0

    def count(self) -> int:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                chunk = fh.read()
        except OSError:
            return max(0, self.lines - 1)
        self.offset += len(chunk)
        self.lines += chunk.count(b"\n")
        return max(0, self.lines - 1)  # the header


def run_hil(cfg: HilConfig, out: str | Path, notice: Callable[[str], object] = print,
            progress: Callable[[float], None] | None = None) -> HilResult:
    """Run one HIL scenario with node processes; write and return its results.

    A run that fails (a node dies, the timeout, SIGTERM / SIGINT) stops every node, leaves
    their finished files and a summary.json that says it failed and why, and raises
    `HilError`. A run that cannot start for want of a bus (`TransportError`) leaves an
    earlier run's files in `out` as they were."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bus = select_transport(cfg.transport, cfg.channel)  # before an earlier run is cleared
    removed = clear_run_files(out)
    if removed:
        notice(f"friction-hil hil: removed {len(removed)} files of an earlier run in {out}")
    start = time.perf_counter()
    try:
        with stopped_by_signals():
            setup, plan, codes = _run_nodes(cfg, out, notice, progress, bus)
        wall = time.perf_counter() - start
        return collect(cfg, out, setup, wall, plan, codes)
    except HilError as exc:
        error = str(exc)
        if isinstance(exc, HilStopped):  # the session has stopped the nodes by now
            unfinished = sorted(p.name for p in out.glob("*.part"))
            error += (f"; every node was stopped, unfinished: {', '.join(unfinished)} (see "
                      "the nodes' logs)" if unfinished
                      else "; every node was stopped and finished its files")
            exc.args = (error,)
        write_json(out / "summary.json", {"status": "failed", "error": error,
                                          "record_errors": record_errors(out),
                                          "files": sorted(p.name for p in out.iterdir())})
        raise


def _run_nodes(cfg: HilConfig, out: Path, notice: Callable[[str], object],
               progress: Callable[[float], None] | None, bus: BusSetup | None = None
               ) -> tuple[BusSetup, tuple[list[int], str], dict[str, int]]:
    n_cpu = os.cpu_count() or 1
    # lockstep: no deadlines, so the logger is not deferred (a starved logger fell behind
    # the nodes on a slow guest), and its stop grace is the lockstep window
    lockstep = cfg.mode == "lockstep"
    with Session(out, cfg.transport, cfg.channel, cfg.log_frames, cfg.startup_timeout,
                 logger_grace=max(LOGGER_GRACE_S, cfg.lockstep_timeout) if lockstep
                 else LOGGER_GRACE_S, logger_nice=0 if lockstep else None,
                 setup=bus, frame_log=Path(cfg.frame_log) if cfg.frame_log else None) as sess:
        assert sess.setup is not None
        if sess.setup.notice:
            notice(f"friction-hil hil: {sess.setup.notice}")
        pin_c = ["--cpu", "0"] if cfg.pin_cpus and n_cpu > 1 else []
        pin_d = ["--cpu", str(n_cpu - 1)] if cfg.pin_cpus and n_cpu > 1 else []
        if cfg.rt_priority is not None:  # else auto: each node decides what it may
            pin_c += ["--rt-priority", str(cfg.rt_priority)]
            pin_d += ["--rt-priority", str(cfg.rt_priority)]
        sentinel = SentinelConfig.for_rate(cfg.scenario.rate_hz)
        plan = sentinel_plan(cfg)
        for cpu in plan[0]:
            gaps, summary = sentinel_files(out, cpu)
            sess.spawn(f"sentinel{cpu}", ["-m", "controller", "sentinel", "--cpu", str(cpu),
                                          "--period-us", repr(sentinel.period_ns / 1e3),
                                          "--threshold-us", repr(sentinel.threshold_ns / 1e3),
                                          "--out", str(gaps), "--summary", str(summary)],
                       bus=False)
        budget = sess.startup_budget()
        commands = {
            "drive": [*drive_args(cfg, out / DRIVE_OPTIONS, budget), *pin_d, "--log",
                      str(out / "drive.csv"), "--summary", str(out / "drive.json")],
            "controller": [*controller_args(cfg, out / CONTROLLER_OPTIONS, budget), *pin_c,
                           "--log", str(out / "controller.csv"), "--summary",
                           str(out / "controller.json")]}
        if cfg.inject:  # before the own drive: it starts at the first FEEDBACK
            faults = [a for kind in cfg.inject for a in ("--fault", kind)]
            commands["injector"] = ["-m", "controller", "inject", *faults,
                                    *cfg.profile.injector_args(cfg), "--count",
                                    str(cfg.inject_count), "--wait-cycle",
                                    repr(2 * budget), "--sent", str(out / INJECTED_FILE)]
        started = {name: sess.spawn(name, commands[name], finishes=name == "injector")
                   for name in cfg.profile.start_order if name in commands}
        drive, ctrl, injector = started["drive"], started["controller"], started.get("injector")
        supervise(sess, cfg, drive, ctrl, progress)
        try:
            ctrl.proc.wait(5.0)  # it exits after answering the last tick
        except subprocess.TimeoutExpired:
            ctrl.stop()
        if ctrl.proc.returncode not in (0, 1, -signal.SIGTERM):
            raise HilError(f"controller exited with {ctrl.proc.returncode}:\n"
                           f"{ctrl.log_tail()}")
        if injector is not None:  # paced by the loop's cycles: none come any more
            try:
                injector.proc.wait(INJECTOR_DRAIN_S)
            except subprocess.TimeoutExpired:
                injector.stop()  # it writes what it sent
        setup = sess.setup
        codes = {"drive": drive.proc.returncode, "controller": ctrl.proc.returncode}
    sess.check_logger()
    return setup, plan, codes


