"""What a HIL run is (`HilConfig`) and what the harness does differently per drive
profile: one `HarnessProfile` per profile in `PROFILES` (name -> profile), the
harness' side of the seam `controller.drives` has in the controller node and
`plant_emulator.drives` in the emulated drive.

Each node gets its options as one strict JSON document (``--config-json``,
`controller.runtime.node_options`): `controller_options`, `drive_options`. A profile
says which nodes start in which order, the options each node gets, what
the drive prints when it goes to its safe stop, the bus schedule (for the bus load),
its own checks of a configuration and the fault classes a live injector may send. A
new profile is one module on each node's side and one `HarnessProfile` here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from controller.bench.closed_loop import WireModel
from controller.bench.fault_injector import CIA402_FAULTS
from controller.bench.processes import STARTUP_S
from controller.bench.scenario import Scenario
from controller.bus.canopen.cia402 import AxisScaling
from controller.bus.canopen.eds import cst_schedule
from controller.bus.own.dbc import signal_format
from controller.bus.own.schedule import MAX_LOOP_RATE_HZ, PeriodicFrame, hil_schedule
from controller.bus.transport import TransportKind
from controller.drives.base import ALIASES, DEFAULT_PROFILE
from controller.drives.canopen_setup import Cia402Settings
from controller.drives.cia402 import wire_of
from controller.node import RESYNC_PERIODS, Limits
from controller.runtime import realtime
from controller.runtime.node_options import write_options
from controller.runtime.timing import LOCKSTEP_WINDOW_S, RunMode

DriveProfile = Literal["friction-hil", "cia402"]
Schedule = tuple[PeriodicFrame, ...]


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
    inject_count: int = 20  # per class, a round every few loop cycles (fault_injector)
    sentinel: bool = True  # real time: stall sentinels attribute misses (root; they cost)
    startup_timeout: float = STARTUP_S  # s for a node to be ready (at least; `Session`)
    lockstep_timeout: float = LOCKSTEP_WINDOW_S  # lockstep: every node's wall-clock window
    drive: DriveProfile = DEFAULT_PROFILE  # the profile both nodes speak
    node_id: int = 5  # cia402: the emulated drive's node id
    node_command: str = "run"  # the controller node's subcommand (or "identify")
    node_args: tuple[str, ...] = ()  # extra flags of that subcommand (after the document)
    c_cycle: bool = False  # the controller runs the C frame layer (run --c-cycle)

    def __post_init__(self) -> None:
        rate = self.scenario.rate_hz
        if self.drive not in PROFILES:
            raise ValueError(f"--drive must be {' or '.join(PROFILES)}, got {self.drive!r}")
        self.profile.check(self)
        if self.rt_priority is not None and not 0 <= self.rt_priority <= realtime.MAX_PRIORITY:
            raise ValueError(f"--rt-priority must be auto or 0..{realtime.MAX_PRIORITY}, got "
                             f"{self.rt_priority!r}")
        if self.c_cycle:
            s = self.scenario
            for ok, need in ((self.profile.c_cycle, f"--drive {c_cycle_profiles()}"),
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
    def profile(self) -> HarnessProfile:
        """What the harness does differently for this run's drive profile."""
        return PROFILES[self.drive]

    @property
    def scaling(self) -> AxisScaling | None:
        """cia402: the axis units both nodes use (the EDS's, with the drive's torque limit
        just above the force limit, as the master sets it; None: this project's frames).
        Reads the EDS: take it once."""
        return self.profile.scaling(self)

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


def override_items(s: Scenario, scope: str) -> list[str]:
    """``SCOPE.NAME=VALUE`` (``--set``) items of the scenario's overrides in one scope."""
    return [f"{key}={value!r}" if not isinstance(value, str) else f"{key}={value}"
            for key, value in s.overrides.items() if key.split(".")[0] == scope]


def control_options(s: Scenario) -> dict[str, object]:
    """The options that rebuild the scenario's control law exactly: what
    ``python -m controller run`` is given."""
    return {"task": s.task, "controller": s.controller, "duration": s.duration,
            "rate": s.rate_hz, "arith": s.arith,
            "pe": [f"{tone.amplitude!r}@{tone.hz!r}@{tone.phase!r}" for tone in s.pe],
            "overrides": override_items(s, "controller")}


def idle_exit_s(cfg: HilConfig, startup_s: float | None = None) -> float:
    """A node's idle exit in the harness: its peer's start-up (`startup_s`, what the
    session allows a node to get ready; None: the configured minimum) and then a lockstep
    window of silence. Only a failsafe: the harness supervises every child and ends the
    run itself."""
    return (cfg.startup_timeout if startup_s is None else startup_s) + cfg.lockstep_timeout


def controller_options(cfg: HilConfig, startup_s: float | None = None) -> dict[str, object]:
    """The controller node's options (``python -m controller run``, argparse names)."""
    lim = cfg.limits
    options: dict[str, object] = {
        **control_options(cfg.scenario), "stale_cycles": cfg.stale_cycles,
        "force_limit": lim.force, "x_min": lim.x_min, "x_max": lim.x_max, "v_max": lim.v_max,
        "idle_exit": idle_exit_s(cfg, startup_s)}
    if cfg.mode == "lockstep":  # no wall-clock period: windows only for a peer that is gone
        options.update(lockstep=True, lockstep_timeout=cfg.lockstep_timeout)
    options.update(cfg.profile.controller_options(cfg))
    if cfg.c_cycle:
        options["c_cycle"] = True
    return options


def drive_options(cfg: HilConfig, startup_s: float | None = None) -> dict[str, object]:
    """The emulated drive's options (``python -m plant_emulator``, argparse names)."""
    return {**cfg.profile.drive_options(cfg, idle_exit_s(cfg, startup_s)),
            "lockstep_timeout": cfg.lockstep_timeout,
            "overrides": override_items(cfg.scenario, "plant")}


def controller_args(cfg: HilConfig, doc: Path, startup_s: float | None = None) -> list[str]:
    """The controller node's command line; its options go into the document `doc`
    (``--config-json``, `controller.runtime.node_options`)."""
    write_options(doc, controller_options(cfg, startup_s))
    return ["-m", "controller", cfg.node_command, "--config-json", str(doc), *cfg.node_args]


def drive_args(cfg: HilConfig, doc: Path, startup_s: float | None = None) -> list[str]:
    """The emulated drive's command line; its options go into the document `doc`."""
    write_options(doc, drive_options(cfg, startup_s))
    return ["-m", "plant_emulator", "--config-json", str(doc)]


# ------------------------------------------------------------------ the profiles


@dataclass(frozen=True)
class HarnessProfile:
    """What the harness does for one drive profile (this base: this project's frames)."""

    name: str = "friction-hil"
    #: The order the nodes start in ("injector" only with live faults).
    start_order: tuple[str, ...] = ("controller", "injector", "drive")
    #: The controller's exit (0, 1) ends the session before the drive's last tick.
    controller_ends_session: bool = False
    #: What the drive's log says once it went to its safe stop.
    safe_stop_marker: str = "SAFE TORQUE OFF"
    c_cycle: bool = True  # the firmware's C frame layer speaks this profile
    command_delay: int = 0  # periods from a feedback to the command answering it applied
    #: The drive has axis units of its own (the axis file's [drive] encoder, rated_torque,
    #: force_per_torque); else the wire fixes them.
    axis_units: bool = False

    def check(self, cfg: HilConfig) -> None:
        """The profile's own checks of a run (ValueError naming the option)."""

    def controller_options(self, cfg: HilConfig) -> dict[str, object]:
        """The controller's options for this profile."""
        return {}

    def drive_options(self, cfg: HilConfig, idle_exit: float) -> dict[str, object]:
        """The emulated drive's options for this profile (`idle_exit`: its failsafe)."""
        s = cfg.scenario
        return {"mode": cfg.mode, "rate": s.rate_hz, "duration": s.duration,
                "variant": s.variant, "cmd_timeout_cycles": cfg.cmd_timeout_cycles,
                "spin_us": cfg.spin, "start_delay": cfg.start_delay}

    def injector_args(self, cfg: HilConfig) -> list[str]:
        """The live fault injector's options for this profile."""
        return []

    def safe_stop_s(self, cfg: HilConfig) -> float:
        """How long the drive takes to go safe once the controller is gone: its command
        timeout plus two periods."""
        return (cfg.cmd_timeout_cycles + 2) / cfg.scenario.rate_hz

    def schedule(self, cfg: HilConfig) -> Schedule:
        """The frames a cycle puts on the bus (`controller.bus.busload`)."""
        return hil_schedule()

    def scaling(self, cfg: HilConfig) -> AxisScaling | None:
        """The axis units of a profile whose drive has them (None: fixed by the wire)."""
        return None

    def wire_model(self, scaling: AxisScaling | None) -> WireModel:
        """The offline bench's model of this profile's wire (quantisation, delay)."""
        return WireModel.can()

    def encoder_step(self, scaling: AxisScaling | None) -> float:
        """One position increment on this profile's wire [m]: FEEDBACK's position LSB."""
        return signal_format("FEEDBACK", "Position").scale


@dataclass(frozen=True)
class Cia402Harness(HarnessProfile):
    """CiA 402 cyclic synchronous torque: the controller is the drive's CANopen master,
    the emulated drive (slave) is up before the master resets it, and the master's
    SYNC paces both."""

    name: str = "cia402"
    start_order: tuple[str, ...] = ("drive", "injector", "controller")
    controller_ends_session: bool = True  # its NMT pre-operational ends the drive's run
    safe_stop_marker: str = "FAULT REACTION"
    c_cycle: bool = False
    command_delay: int = 1  # the RPDO after SYNC k takes effect at SYNC k+1
    axis_units: bool = True

    def check(self, cfg: HilConfig) -> None:
        if not 1 <= cfg.node_id <= 126:
            raise ValueError(f"--node-id must be in 1..126 (127 is the master), got "
                             f"{cfg.node_id!r}")
        if cfg.inject:
            bad = [k for k in cfg.inject if k not in CIA402_FAULTS]
            if bad:
                raise ValueError(f"--drive cia402 injects only {', '.join(CIA402_FAULTS)}"
                                 f", not {', '.join(bad)}")
        cfg.limits.check(wire_of(self.scaling(cfg)))

    def controller_options(self, cfg: HilConfig) -> dict[str, object]:
        return {"drive": self.name, "node_id": cfg.node_id}

    def drive_options(self, cfg: HilConfig, idle_exit: float) -> dict[str, object]:
        # SYNC paces it; the master sets its period (0x60C2)
        s = cfg.scenario
        return {"drive": self.name, "node_id": cfg.node_id, "mode": cfg.mode,
                "duration": s.duration, "variant": s.variant, "idle_exit": idle_exit,
                "exit_on_session_end": True}

    def injector_args(self, cfg: HilConfig) -> list[str]:
        return ["--node-id", str(cfg.node_id)]

    def safe_stop_s(self, cfg: HilConfig) -> float:
        """The master's heartbeat timeout: the drive's fault reaction follows it."""
        return Cia402Settings(cfg.node_id).master_heartbeat_timeout_ms / 1e3

    def schedule(self, cfg: HilConfig) -> Schedule:
        settings = Cia402Settings(cfg.node_id)
        return cst_schedule(round(settings.drive_heartbeat_ms * 1e-3 * cfg.scenario.rate_hz))

    def scaling(self, cfg: HilConfig) -> AxisScaling:
        """The EDS's axis units (reads the EDS)."""
        settings = Cia402Settings(cfg.node_id)
        return settings.axis_scaling(settings.object_dictionary(), cfg.limits.force)

    def wire_model(self, scaling: AxisScaling | None) -> WireModel:
        return WireModel.cia402(scaling or AxisScaling())

    def encoder_step(self, scaling: AxisScaling | None) -> float:
        """One encoder increment of the axis units (0x608F, 0x6091) [m]."""
        return (scaling or AxisScaling()).metres_per_increment


def c_cycle_profiles() -> str:
    """The profiles whose frames the firmware's C frame layer speaks ("a or b")."""
    return " or ".join(name for name, p in PROFILES.items() if p.c_cycle)


#: Drive profile -> what the harness does for it.
PROFILES: dict[str, HarnessProfile] = {p.name: p for p in (HarnessProfile(), Cia402Harness())}


def profile_named(name: str) -> HarnessProfile:
    """The harness profile of `name` (or an alias); ValueError naming the known ones."""
    profile = PROFILES.get(ALIASES.get(name, name))
    if profile is None:
        known = ", ".join([*PROFILES, *(f"{a} ({n})" for a, n in ALIASES.items())])
        raise ValueError(f"unknown drive profile {name!r}; known: {known}")
    return profile
