"""The HIL harness: plant emulator, controller and a frame logger as processes on one bus.

``friction-hil hil --task step --controller static --duration 10 --mode realtime --out DIR``
(or `main_hil` / `run_hil`): picks the transport (`controller.bus.transport.select_transport`:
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
  summary and log.

`offline_replay` runs the offline bench with the CAN wire model and the drive's record of
which command it applied, which reproduces a run bit for bit (a lockstep run needs no
record: every tick applies its own command).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from controller.bench.closed_loop import (
    TRACE_COLUMNS,
    WIRE_COLUMNS,
    Trace,
    WireModel,
    run_closed_loop,
    write_trace_csv,
)
from controller.bench.fault_injector import CIA402_FAULTS
from controller.bench.frame_logger import LoggerSummary
from controller.bench.launcher import Launched, launch, module_of, preload_seconds, warm
from controller.bench.scenario import Scenario, run_summary
from controller.bench.stall_sentinel import (
    MAX_CPUS,
    PRIORITY,
    Attribution,
    SentinelConfig,
    attribute_misses,
    read_gaps,
    stalled_intervals,
    stalled_ns,
)
from controller.bench.summary import (
    BusLoad,
    ComputeStats,
    CpuInfo,
    CpuShare,
    FaultsInfo,
    FramesInfo,
    HilInfo,
    HilSummary,
    PlatformStalls,
    RealtimeInfo,
)
from controller.bus.busload import bus_load, mean_bits_per_cycle
from controller.bus.canopen.cia402 import AxisScaling
from controller.bus.canopen.eds import cst_schedule
from controller.bus.own.schedule import MAX_LOOP_RATE_HZ, hil_schedule
from controller.bus.report import NodeSummary
from controller.bus.transport import (
    RCVBUF_BYTES,
    BusSetup,
    TransportKind,
    open_bus,
    select_transport,
    write_bus_config,
)
from controller.drives.canopen_setup import Cia402Settings
from controller.drives.cia402 import wire_of
from controller.fixed.registry import build_controller
from controller.node import BASE_COLUMNS, RESYNC_PERIODS, ControllerSummary, Limits
from controller.runtime import realtime
from controller.runtime.process import die_with_parent
from controller.runtime.records import (
    from_jsonable,
    read_float_columns,
    read_json,
    write_csv,
    write_json,
)
from controller.runtime.timing import LOCKSTEP_WINDOW_S, RunMode, latency_stats
from plant_emulator.drives.own import DriveSummary
from plant_emulator.plant.stepper import Plant

DriveProfile = Literal["friction-hil", "cia402"]
LOG_FILE = "frames.blf"
LOGGER_GRACE_S = 30.0  # the frame logger's time to drain and close its file after SIGTERM
STARTUP_S = 120.0  # a node's time to get ready, at the least (`Session.startup_budget`)
STARTUP_PACE = 10.0  # ... and at least this many times the slowest start-up seen so far
INJECTED_FILE = "injected.csv"


class HilError(RuntimeError):
    """A node crashed or the run timed out (children are stopped)."""


class HilStartError(HilError):
    """A node did not start (the run could not begin)."""


# ------------------------------------------------------------------ processes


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


# ------------------------------------------------------------------ a run


@dataclass(frozen=True)
class HilConfig:
    """One HIL run: the scenario plus harness and node settings."""

    scenario: Scenario
    mode: RunMode = "realtime"
    transport: TransportKind = "auto"
    channel: str = "vcan0"
    stale_cycles: int = 10
    cmd_timeout_cycles: int = 10
    limits: Limits = field(default_factory=Limits)
    spin_us: float | None = None  # None: 200 us with >= 2 CPUs, else 0 (sleep only)
    timeout: float | None = None  # wall seconds for the run (None: from the duration)
    pin_cpus: bool = False  # drive on the last CPU, controller on the first
    rt_priority: int | None = None  # both nodes' SCHED_FIFO (None: auto, 0: normal; realtime)
    start_delay: float = 0.5  # s from the drive's start to tick 0 (real time)
    plot: bool = True
    log_frames: bool = True
    frame_log: str | None = None  # the frame log's path (None: frames.blf beside the rest)
    inject: tuple[str, ...] = ()  # fault_injector.LIVE_FAULTS sent by a third process
    inject_count: int = 20  # per class
    inject_rate: float = 20.0  # injections per second
    overruns: tuple[tuple[int, int], ...] = ()  # (tick, us): controller busy-waits (tests)
    sentinel: bool = True  # real time: stall sentinels attribute misses (root; they cost)
    startup_timeout: float = STARTUP_S  # s for a node to be ready (at least; `Session`)
    lockstep_timeout: float = LOCKSTEP_WINDOW_S  # lockstep: every node's wall-clock window
    drive: DriveProfile = "friction-hil"  # the profile both nodes speak
    node_id: int = 5  # cia402: the emulated drive's node id
    node_command: str = "run"  # the controller node's subcommand ("identify": issue 17)
    node_args: tuple[str, ...] = ()  # extra options of that subcommand
    c_cycle: bool = False  # the controller runs the C frame layer (run --c-cycle)

    def __post_init__(self) -> None:
        rate = self.scenario.rate_hz
        if self.drive not in ("friction-hil", "cia402"):
            raise ValueError(f"--drive must be friction-hil or cia402, got {self.drive!r}")
        if self.drive == "cia402":
            if not 1 <= self.node_id <= 126:
                raise ValueError(f"--node-id must be in 1..126 (127 is the master), got "
                                 f"{self.node_id!r}")
            if self.inject:
                bad = [k for k in self.inject if k not in CIA402_FAULTS]
                if bad:
                    raise ValueError(f"--drive cia402 injects only {', '.join(CIA402_FAULTS)}"
                                     f", not {', '.join(bad)}")
            self.limits.check(wire_of(self.scaling))
        if self.rt_priority is not None and not 0 <= self.rt_priority <= realtime.MAX_PRIORITY:
            raise ValueError(f"--rt-priority must be auto or 0..{realtime.MAX_PRIORITY}, got "
                             f"{self.rt_priority!r}")
        if self.c_cycle:
            s = self.scenario
            for ok, need in ((self.drive == "friction-hil", "--drive friction-hil"),
                             (self.mode == "lockstep", "--mode lockstep"),
                             (s.controller == "adaptive" and s.arith == "fixed",
                              "--controller adaptive --arith fixed"),
                             (self.node_command == "run", "the run node")):
                if not ok:
                    raise ValueError(f"--c-cycle needs {need} (the firmware's frame layer "
                                     "in lockstep)")
        if rate > MAX_LOOP_RATE_HZ:
            raise ValueError(f"--rate {rate:g} Hz is above {MAX_LOOP_RATE_HZ:g} Hz, what the "
                             "node loops and the bus can carry (controller.bus.own.schedule)")
        if not 1 <= self.stale_cycles < RESYNC_PERIODS or self.cmd_timeout_cycles < 1:
            raise ValueError(f"--stale-cycles must be in 1..{RESYNC_PERIODS - 1} and "
                             "--cmd-timeout-cycles >= 1")
        if not (math.isfinite(self.start_delay) and 0.0 <= self.start_delay <= 60.0):
            raise ValueError(f"--start-delay must be in [0, 60] s, got {self.start_delay!r}")
        if self.spin_us is not None and not (math.isfinite(self.spin_us)
                                             and 0.0 <= self.spin_us <= 1e6 / rate):
            raise ValueError(f"--spin-us must be in [0, {1e6 / rate:g}] us (one period), "
                             f"got {self.spin_us!r}")
        if self.timeout is not None and not (math.isfinite(self.timeout) and self.timeout > 0):
            raise ValueError(f"--timeout must be a finite number > 0 s, got {self.timeout!r}")
        for name in ("startup_timeout", "lockstep_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 3600):
                raise ValueError(f"{name} must be in (0, 3600] s, got {value!r}")

    @property
    def scaling(self) -> AxisScaling:
        """cia402: the axis units both nodes use (the EDS's, with the drive's torque limit
        just above the force limit, as the master sets it). Reads the EDS: take it once."""
        settings = Cia402Settings(self.node_id)
        return settings.axis_scaling(settings.object_dictionary(), self.limits.force)

    @property
    def spin(self) -> float:
        if self.spin_us is not None:
            return self.spin_us
        return 200.0 if (os.cpu_count() or 1) >= 2 else 0.0

    @property
    def wall_timeout(self) -> float:
        if self.timeout is not None:
            return self.timeout
        return 120.0 + 3.0 * self.scenario.duration + 0.05 * self.scenario.n_steps


def override_args(s: Scenario, scope: str) -> list[str]:
    """``--set SCOPE.NAME=VALUE`` options of the scenario's overrides in one scope."""
    args = []
    for key, value in s.overrides.items():
        if key.split(".")[0] == scope:
            args += ["--set", f"{key}={value!r}" if not isinstance(value, str)
                     else f"{key}={value}"]
    return args


def control_args(s: Scenario) -> list[str]:
    """Command-line options that rebuild the scenario's control law exactly (floats as
    repr): what ``python -m controller run`` is given."""
    args = ["--task", s.task, "--controller", s.controller, "--duration", repr(s.duration),
            "--rate", repr(s.rate_hz), "--arith", s.arith]
    for tone in s.pe:
        args += ["--pe", f"{tone.amplitude!r}@{tone.hz!r}@{tone.phase!r}"]
    return args + override_args(s, "controller")


def idle_exit_s(cfg: HilConfig, startup_s: float | None = None) -> float:
    """A node's idle exit in the harness: its peer's start-up (`startup_s`, what the
    session allows a node to get ready; None: the configured minimum) and then a lockstep
    window of silence. Only a failsafe: the harness supervises every child and ends the
    run itself."""
    return (cfg.startup_timeout if startup_s is None else startup_s) + cfg.lockstep_timeout


def controller_args(cfg: HilConfig, startup_s: float | None = None) -> list[str]:
    s = cfg.scenario
    lim = cfg.limits
    idle = idle_exit_s(cfg, startup_s)
    args = ["-m", "controller", cfg.node_command, *control_args(s), *cfg.node_args,
            "--stale-cycles",
            str(cfg.stale_cycles), "--force-limit", repr(lim.force), "--x-min", repr(lim.x_min),
            "--x-max", repr(lim.x_max), "--v-max", repr(lim.v_max), "--idle-exit", repr(idle)]
    if cfg.mode == "lockstep":  # no wall-clock period: windows only for a peer that is gone
        args += ["--lockstep", "--lockstep-timeout", repr(cfg.lockstep_timeout)]
    if cfg.drive == "cia402":
        args += ["--drive", "cia402", "--node-id", str(cfg.node_id)]
    if cfg.c_cycle:
        args.append("--c-cycle")
    for tick, us in cfg.overruns:
        args += ["--overrun", f"{tick}:{us}"]
    return args


def drive_args(cfg: HilConfig, startup_s: float | None = None) -> list[str]:
    s = cfg.scenario
    window = ["--lockstep-timeout", repr(cfg.lockstep_timeout)]
    if cfg.drive == "cia402":  # SYNC paces it; the master sets its period (0x60C2)
        idle = idle_exit_s(cfg, startup_s)
        return ["-m", "plant_emulator", "--drive", "cia402", "--node-id", str(cfg.node_id),
                "--mode", cfg.mode, "--duration", repr(s.duration), "--variant", s.variant,
                "--idle-exit", repr(idle), "--exit-on-session-end", *window,
                *override_args(s, "plant")]
    args = ["-m", "plant_emulator", "--mode", cfg.mode, "--rate", repr(s.rate_hz),
            "--duration", repr(s.duration), "--variant", s.variant,
            "--cmd-timeout-cycles", str(cfg.cmd_timeout_cycles), "--spin-us", repr(cfg.spin),
            "--start-delay", repr(cfg.start_delay), *window]
    return args + override_args(s, "plant")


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


def sentinel_files(out: Path, cpu: int) -> tuple[Path, Path]:
    return out / f"sentinel-cpu{cpu}.csv", out / f"sentinel-cpu{cpu}.json"


@dataclass
class HilResult:
    trace: Trace
    summary: HilSummary
    out: Path
    drive: dict[str, np.ndarray]
    controller: dict[str, np.ndarray]


#: Files a run writes into its folder (glob patterns); an earlier run's are removed first.
RUN_FILES = ("frames.blf", "timing.csv", "trace.csv", "trace.png", "summary.json",
             "bus.conf", "drive.csv", "controller.csv", "*.csv.part", "drive.json",
             "controller.json", "logger.json", "*.log", INJECTED_FILE, "sentinel-cpu*.csv",
             "sentinel-cpu*.json", ".*.ready")
SUPERVISE_S = 0.1  # the harness looks at every child this often (a death is seen in 0.1 s)
DRIVE_END_GRACE_S = 10.0  # after the controller's last tick, for the drive to finish


class HilStopped(HilError):
    """The harness was stopped by SIGTERM / SIGINT (every node stopped, files finished)."""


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
        raise HilStopped(f"stopped by {signal.Signals(signum).name}; every node was stopped "
                         "and finished its files")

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
                                                   cfg.drive == "cia402" or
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
    timeout = (cfg.cmd_timeout_cycles + 2) / cfg.scenario.rate_hz
    marker = "SAFE TORQUE OFF"
    if cfg.drive == "cia402":
        timeout, marker = Cia402Settings(cfg.node_id).master_heartbeat_timeout_ms / 1e3, \
            "FAULT REACTION"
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
        write_json(out / "summary.json", {"status": "failed", "error": str(exc),
                                          "record_errors": record_errors(out),
                                          "files": sorted(p.name for p in out.iterdir())})
        raise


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
        drive_cmd = [*drive_args(cfg, budget), *pin_d, "--log", str(out / "drive.csv"), "--summary",
                     str(out / "drive.json")]
        ctrl_cmd = [*controller_args(cfg, budget), *pin_c, "--log", str(out / "controller.csv"),
                    "--summary", str(out / "controller.json")]
        if cfg.drive == "cia402":  # the drive (slave) is up before the master resets it
            drive = sess.spawn("drive", drive_cmd)
        ctrl = sess.spawn("controller", ctrl_cmd)
        injector = None
        if cfg.inject:  # before the drive: it starts at the first FEEDBACK
            faults = [a for kind in cfg.inject for a in ("--fault", kind)]
            node = ["--node-id", str(cfg.node_id)] if cfg.drive == "cia402" else []
            injector = sess.spawn("injector", ["-m", "controller", "inject", *faults, *node,
                                               "--count", str(cfg.inject_count), "--rate",
                                               repr(cfg.inject_rate), "--delay", "0.2",
                                               "--sent", str(out / INJECTED_FILE)],
                                  finishes=True)
        if cfg.drive != "cia402":
            drive = sess.spawn("drive", drive_cmd)
        supervise(sess, cfg, drive, ctrl, progress)
        try:
            ctrl.proc.wait(5.0)  # it exits after answering the last tick
        except subprocess.TimeoutExpired:
            ctrl.stop()
        if ctrl.proc.returncode not in (0, 1, -signal.SIGTERM):
            raise HilError(f"controller exited with {ctrl.proc.returncode}:\n"
                           f"{ctrl.log_tail()}")
        if injector is not None:
            try:
                injector.proc.wait(30.0)
            except subprocess.TimeoutExpired:
                injector.stop()
        setup = sess.setup
        codes = {"drive": drive.proc.returncode, "controller": ctrl.proc.returncode}
    sess.check_logger()
    return setup, plan, codes


# ------------------------------------------------------------------ results


def read_record(path: Path) -> dict[str, np.ndarray]:
    """A node's per-cycle record (CSV) as float arrays (bit-exact)."""
    return {k: np.asarray(v, dtype=float) for k, v in read_float_columns(path).items()}


def read_summary(path: Path, cls: type) -> object | None:
    """A node's JSON summary as its dataclass, None if the node wrote none."""
    return from_jsonable(cls, read_json(path)) if path.exists() else None


def merge_trace(cfg: HilConfig, drive: dict[str, np.ndarray],
                ctrl: dict[str, np.ndarray]) -> Trace:
    """The run as a `Trace` with the offline bench's columns (+ WIRE_COLUMNS)."""
    s = cfg.scenario
    n = len(drive["tick"])
    ticks = drive["tick"].astype(int)
    row_of = {int(k): i for i, k in enumerate(ctrl["tick"])} if len(ctrl["tick"]) else {}
    idx = np.array([row_of.get(int(k), -1) for k in ticks], dtype=int)
    have = idx >= 0

    def from_ctrl(name: str) -> np.ndarray:
        col = np.full(n, math.nan)
        if name in ctrl:
            col[have] = ctrl[name][idx[have]]
        return col

    ref = s.control.reference()
    xd, vd, xd_nom = from_ctrl("xd"), from_ctrl("vd"), from_ctrl("xd_nom")
    for i in np.flatnonzero(~np.isfinite(xd)):  # ticks the controller did not answer
        sample = ref.sample(drive["t"][i])
        xd[i], vd[i], xd_nom[i] = sample.xd, sample.vd, ref.nominal(drive["t"][i]).xd
    columns = {"t": drive["t"], "x": drive["x"], "v": drive["v"], "z": drive["z"],
               "xd": xd, "vd": vd, "u": from_ctrl("u"), "F": drive["F"], "xd_nom": xd_nom,
               "x_meas": from_ctrl("x_meas"), "v_meas": from_ctrl("v_meas"),
               "u_applied": drive["u_applied"]}
    assert set(columns) == set(TRACE_COLUMNS) | set(WIRE_COLUMNS)
    for name in ctrl:
        if name not in BASE_COLUMNS:
            columns[name] = from_ctrl(name)
    return Trace(1.0 / s.rate_hz, columns)


def timing_table(drive: dict[str, np.ndarray], ctrl: dict[str, np.ndarray]
                 ) -> tuple[list[str], list[tuple[object, ...]]]:
    """Per-cycle timing rows joined by tick (times in us, NaN where not measured)."""
    row_of = {int(k): i for i, k in enumerate(ctrl["tick"])} if len(ctrl["tick"]) else {}
    names = ["tick", "late", "cmd_tick", "wake_lateness_us", "drive_compute_us",
             "ctrl_compute_us", "turnaround_us", "feedback_latency_us", "loop_rtt_us"]
    rows = []
    drive_row = {int(k): i for i, k in enumerate(drive["tick"])}
    for i, k in enumerate(drive["tick"].astype(int)):
        j = row_of.get(int(k))
        fb_tx = drive["fb_tx_ns"][i]
        cmd_rx = drive["cmd_rx_ns"][i]
        c_comp = ctrl["compute_ns"][j] / 1e3 if j is not None else math.nan
        c_turn = ctrl["turnaround_ns"][j] / 1e3 if j is not None else math.nan
        fb_lat = (ctrl["kernel_rx_ns"][j] - fb_tx) / 1e3 if j is not None else math.nan
        # the loop: the feedback of the tick the applied command answered -> its arrival
        # (the same tick in this project's frames, the one before with CiA 402)
        answered = drive_row.get(int(drive["cmd_tick"][i]))
        rtt = ((cmd_rx - drive["fb_tx_ns"][answered]) / 1e3
               if cmd_rx >= 0 and answered is not None else math.nan)
        rows.append((k, int(drive["late"][i]), int(drive["cmd_tick"][i]),
                     drive["lateness_ns"][i] / 1e3, drive["compute_ns"][i] / 1e3, c_comp,
                     c_turn, fb_lat, rtt))
    return names, rows


def _cpu(summary: NodeSummary | LoggerSummary | None) -> CpuShare:
    if summary is None:
        return CpuShare(math.nan, math.nan, math.nan, math.nan)
    loop = getattr(summary, "loop_s", summary.wall_s)
    return CpuShare.of(summary.cpu_user_s, summary.cpu_sys_s, loop, summary.wall_s)


def _bus_load(cfg: HilConfig, logged: int, seconds: float) -> BusLoad:
    rate_hz = cfg.scenario.rate_hz
    if cfg.drive == "cia402":
        settings = Cia402Settings(cfg.node_id)
        schedule = cst_schedule(round(settings.drive_heartbeat_ms * 1e-3 * rate_hz))
    else:
        schedule = hil_schedule()
    bits = mean_bits_per_cycle(schedule)
    return BusLoad(bits, bus_load(bits, 500e3, rate_hz), bus_load(bits, 1e6, rate_hz), logged,
                   logged / seconds if seconds > 0 else math.nan)


def attribute(cfg: HilConfig, out: Path, drive: dict[str, np.ndarray],
              plan: tuple[list[int], str]
              ) -> tuple[Attribution, PlatformStalls, list[tuple[int, int]]]:
    """Split the drive's late ticks by the gaps of the sentinels `plan` started
    (`sentinel_plan`; `controller.bench.stall_sentinel`); also the stalled intervals
    (every watched CPU at once; [] without sentinels)."""
    late = [int(k) for k in drive["tick"][drive["late"] > 0]]
    cpus, reason = plan
    files = [sentinel_files(out, cpu) for cpu in cpus]
    if cpus and not all(g.exists() for g, _ in files):
        cpus, reason = [], "a sentinel wrote no record"
    if not cpus:
        return Attribution(False, (), tuple(late), reason), PlatformStalls(False, reason), []
    intervals = stalled_intervals([read_gaps(g) for g, _ in files])
    due = (drive["wake_ns"] - drive["lateness_ns"]).astype(np.int64)
    period = round(1e9 / cfg.scenario.rate_hz)
    platform, loop = attribute_misses(late, due, period, intervals)
    lengths = [b - a for a, b in intervals]
    stalls = PlatformStalls(True, "", cpus, len(intervals), sum(lengths) / 1e6,
                            max(lengths, default=0) / 1e6,
                            [read_json(s) for _, s in files if s.exists()])
    return Attribution(True, platform, loop), stalls, intervals


def stall_around(cfg: HilConfig, drive: dict[str, np.ndarray],
                 intervals: Sequence[tuple[int, int]], tick: int) -> tuple[int, float]:
    """(periods, ms): how long every CPU was stalled at once from `periods` before tick
    `tick` to twice that after it (`periods`: the command timeout's window, the stale
    window's if wider; a drive's timeout is dated after the silence, a controller's stale
    fault by the last tick it received, before it): whether a platform stall explains a
    fault there."""
    periods = max(cfg.cmd_timeout_cycles, cfg.stale_cycles)
    due = drive["wake_ns"] - drive["lateness_ns"]
    ticks = drive["tick"].astype(int)
    period = round(1e9 / cfg.scenario.rate_hz)
    at = np.flatnonzero(ticks == tick)
    if not at.size:
        return periods, math.nan
    t_k = int(due[at[0]])
    return periods, stalled_ns(intervals, t_k - periods * period,
                               t_k + (2 * periods + 1) * period) / 1e6


def collect(cfg: HilConfig, out: Path, setup: BusSetup, wall: float,
            plan: tuple[list[int], str], codes: dict[str, int] | None = None) -> HilResult:
    """Read the nodes' outputs back; write trace.csv, timing.csv and summary.json.

    The run is "faulted" when the controller latched a fault, the drive went to safe
    torque off, or a node said so by its exit code (1: e.g. no FEEDBACK at all)."""
    s = cfg.scenario
    drive = read_record(out / "drive.csv")
    ctrl = read_record(out / "controller.csv")
    d_sum = read_summary(out / "drive.json", DriveSummary)
    c_sum = read_summary(out / "controller.json", ControllerSummary)
    l_sum = read_summary(out / "logger.json", LoggerSummary)
    assert d_sum is None or isinstance(d_sum, DriveSummary)
    assert c_sum is None or isinstance(c_sum, ControllerSummary)
    assert l_sum is None or isinstance(l_sum, LoggerSummary)
    if len(drive["tick"]) < 2 or d_sum is None:
        raise HilError(f"the drive recorded {len(drive['tick'])} ticks")
    trace = merge_trace(cfg, drive, ctrl)
    names, rows = timing_table(drive, ctrl)
    write_csv(out / "timing.csv", names, rows)
    n = len(drive["tick"])
    misses = int(np.sum(drive["late"]))
    attribution, stalls, intervals = attribute(cfg, out, drive, plan)
    fault_ticks = [ev.tick for ev in (c_sum.fault_events if c_sum else [])]
    if d_sum.sto is not None:
        fault_ticks.append(d_sum.sto.tick)
    fault_tick = min(fault_ticks, default=None)
    window, stalled_ms = (stall_around(cfg, drive, intervals, fault_tick)
                          if fault_tick is not None and stalls.available else (0, None))
    stopped = record_errors(out)  # a record that stopped (disk full) is a faulted run
    empty = latency_stats([])
    summary = HilSummary(
        run=run_summary(s, trace, wall),
        hil=HilInfo(cfg.mode, setup.kind, setup.describe(), setup.notice, cfg.spin,
                    len(ctrl["tick"]), cfg.drive),
        deadline_misses=misses,
        deadline_miss_fraction=misses / n,
        late_ticks=list(d_sum.late_ticks),
        miss_attribution=attribution,
        platform_stalls=stalls,
        turnaround_us=latency_stats(ctrl["turnaround_ns"]),
        compute_us=ComputeStats(latency_stats(ctrl["compute_ns"]),
                                latency_stats(drive["compute_ns"])),
        wakeup_lateness_us=latency_stats(drive["lateness_ns"][1:]) if cfg.mode == "realtime"
        else empty,
        loop_rtt_us=latency_stats([1e3 * r for _k, *_, r in rows]),
        frames=FramesInfo(d_sum.rx, c_sum.rx if c_sum else None, dict(d_sum.tx),
                          dict(c_sum.tx) if c_sum else {},
                          l_sum.frames if l_sum else None,
                          (cfg.frame_log or LOG_FILE) if cfg.log_frames else None),
        faults=FaultsInfo(list(c_sum.fault_events) if c_sum else [], d_sum.sto),
        cpu=CpuInfo(_cpu(d_sum), _cpu(c_sum), _cpu(l_sum)),
        bus_load=_bus_load(cfg, l_sum.frames if l_sum else 0, d_sum.loop_s),
        status="faulted" if (c_sum is None or c_sum.fault_events or d_sum.sto is not None
                             or any(rc == 1 for rc in (codes or {}).values())
                             or stopped) else "ok",
        exit_codes=dict(codes or {}),
        record_errors=stopped,
        realtime=RealtimeInfo(
            n, misses, misses / n, len(attribution.loop) if attribution.available else None,
            len(attribution.platform) if attribution.available else None,
            stalls.intervals if stalls.available else None,
            stalls.ms_total if stalls.available else None, attribution.reason,
            c_sum.realtime if c_sum else None, d_sum.realtime, fault_tick, window,
            stalled_ms),
    )
    write_results(trace, summary, out)
    return HilResult(trace, summary, out, drive, ctrl)


def write_results(trace: Trace, summary: HilSummary, out: Path) -> None:
    """trace.csv (as `friction-hil simulate` writes it) and summary.json."""
    write_trace_csv(out / "trace.csv", trace)
    write_json(out / "summary.json", summary)


def offline_replay(scenario: Scenario, applied: Sequence[int] | None = None,
                   scaling: AxisScaling | None = None) -> Trace:
    """The offline bench through the wire model (`WireModel.can(applied)`, or with
    `scaling` `WireModel.cia402`: one period of delay unless `applied` says otherwise):
    what a HIL run must equal."""
    s = scenario
    wire = WireModel.can(applied) if scaling is None else WireModel.cia402(scaling, applied)
    return run_closed_loop(build_controller(s.control), Plant(s.plant), s.control.reference(),
                           s.duration, wire=wire)
