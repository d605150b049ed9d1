"""Typed summaries of a run: `Metrics` (figures over the second half), `RunSummary`
(``friction-hil simulate``) and `HilSummary` (``friction-hil hil``, built from the node
summaries of `controller.node`, `plant_emulator.drives.own` and the frame logger's). JSON keys
and their order are the dataclass fields' (`to_json`), and every reader works on the
dataclasses, so a misspelt key is a type error, not a KeyError.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from controller.bench.stall_sentinel import Attribution
from controller.bus.rejects import RxStats
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.node import FaultEvent
from controller.runtime.realtime import Realtime
from controller.runtime.records import jsonable
from controller.runtime.timing import LatencyStats
from plant_emulator.drives.own import StoEvent
from plant_emulator.plant.params import PlantParams


@dataclass(frozen=True)
class Metrics:
    """Figures of merit over the second half of a run (after transients): error to the
    nominal trajectory (without p.e., as the thesis' figures), share of samples stuck
    (|v| < vc), force level, and the error to the commanded trajectory (p.e. included:
    what the loop was asked to follow)."""

    duration_s: float
    max_abs_error_m: float
    rms_error_m: float
    stick_fraction: float
    max_abs_force_n: float
    peak_force_n: float  # over the whole run
    rms_error_cmd_m: float = float("nan")  # to xd, the nominal trajectory plus the p.e.


@dataclass(frozen=True)
class RunSummary:
    """What ``friction-hil simulate`` reports of one scenario (`to_json` flattens the
    metrics into the top level, as the summary.json of every run has them)."""

    task: str
    controller: str
    variant: str
    arith: str
    rate_hz: float
    pe: tuple[Tone, ...]
    overrides: dict[str, object]
    metrics: Metrics
    n_steps: int
    wall_time_s: float
    plant_params: PlantParams
    controller_params: ControllerParams

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "metrics":
                out.update(jsonable(value))
            else:
                out[f.name] = jsonable(value)
        return out


# --------------------------------------------------------------------------- HIL


@dataclass(frozen=True)
class HilInfo:
    mode: str
    transport: str
    bus: str
    notice: str
    spin_us: float
    controller_cycles: int
    drive_profile: str = "friction-hil"


@dataclass(frozen=True)
class PlatformStalls:
    """Intervals when every watched CPU was stalled at once (`controller.bench.stall_sentinel`)."""

    available: bool
    reason: str = ""
    cpus: list[int] = field(default_factory=list)
    intervals: int = 0
    ms_total: float = 0.0
    ms_max: float = 0.0
    sentinels: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class ComputeStats:
    controller: LatencyStats
    drive: LatencyStats


@dataclass(frozen=True)
class FramesInfo:
    drive: RxStats | None
    controller: RxStats | None
    drive_tx: dict[str, int]
    controller_tx: dict[str, int]
    logged: int | None
    log_file: str | None


@dataclass(frozen=True)
class FaultsInfo:
    controller: list[FaultEvent]
    drive: StoEvent | None


@dataclass(frozen=True)
class CpuShare:
    """CPU seconds of a node and their share of its wall time."""

    user_s: float
    sys_s: float
    loop_s: float
    cpu_fraction_of_wall: float

    @classmethod
    def of(cls, user_s: float, sys_s: float, loop_s: float, wall_s: float) -> CpuShare:
        return cls(user_s, sys_s, loop_s, (user_s + sys_s) / wall_s if wall_s > 0 else
                   float("nan"))


@dataclass(frozen=True)
class CpuInfo:
    drive: CpuShare
    controller: CpuShare
    logger: CpuShare


@dataclass(frozen=True)
class BusLoad:
    bits_per_cycle: float
    load_500k: float
    load_1M: float
    frames_logged: int
    frames_per_s_logged: float


@dataclass(frozen=True)
class RealtimeInfo:
    """A run's misses next to the platform's over the same window (the stall sentinels':
    `platform_gaps` intervals, `platform_gap_ms` in all, when every watched CPU was
    stalled at once), and how each node was scheduled (`Realtime`: policy, priority,
    memory locked, what was asked and why it was not got). The split is None when no
    sentinel ran (`why_not_attributed`)."""

    cycles: int
    misses: int
    miss_fraction: float
    loop_misses: int | None
    platform_misses: int | None
    platform_gaps: int | None
    platform_gap_ms: float | None
    why_not_attributed: str
    controller: Realtime | None
    drive: Realtime | None
    fault_tick: int | None = None  # the first tick either node faulted at
    fault_window_periods: int = 0  # stall_at_fault_ms: from this many periods before it
    # to twice as many after
    stall_at_fault_ms: float | None = None  # every CPU stalled at once in that window
    disturbed_cycles: int | None = None  # cycles with a gap of some CPU's sentinel

    def text(self) -> str:
        """``misses N of M (x %): L by the loop, P in platform stalls; the platform: G
        gaps over T ms, D cycles disturbed on some CPU`` (or why the misses are not split)."""
        head = f"misses {self.misses} of {self.cycles} ({100 * self.miss_fraction:.3f} %)"
        if self.loop_misses is None:
            return f"{head}: not split into loop and platform ({self.why_not_attributed})"
        text = (f"{head}: {self.loop_misses} by the loop, {self.platform_misses} in "
                f"platform stalls; the platform: {self.platform_gaps} gaps over "
                f"{self.platform_gap_ms:.1f} ms, {self.disturbed_cycles} cycles disturbed "
                f"on some CPU")
        ms = self.stall_at_fault_ms
        if self.fault_tick is not None and ms is not None and ms > 0:
            text += (f"\nthe fault at tick {self.fault_tick} came with a platform stall: "
                     f"every CPU stalled {ms:.1f} ms at once from "
                     f"{self.fault_window_periods} periods before it to "
                     f"{2 * self.fault_window_periods} after")
        return text

    def scheduling_text(self) -> str:
        """``nodes: controller SCHED_FIFO 10, memory locked; drive ...`` (what was asked
        and why not, where a node did not get it)."""
        parts = []
        for name in ("controller", "drive"):
            rt: Realtime | None = getattr(self, name)
            if rt is None:
                parts.append(f"{name} not reported")
                continue
            parts.append(f"{name} {rt.got()}")
        return "nodes: " + "; ".join(parts)


@dataclass(frozen=True)
class HilSummary:
    """What ``friction-hil hil`` reports: the run's figures as `RunSummary` has them, then
    the harness' (deadline misses and their attribution, latencies, frames, faults, CPU,
    bus load)."""

    run: RunSummary
    hil: HilInfo
    deadline_misses: int
    deadline_miss_fraction: float
    late_ticks: list[int]
    miss_attribution: Attribution
    platform_stalls: PlatformStalls
    turnaround_us: LatencyStats
    compute_us: ComputeStats
    wakeup_lateness_us: LatencyStats
    loop_rtt_us: LatencyStats
    frames: FramesInfo
    faults: FaultsInfo
    cpu: CpuInfo
    bus_load: BusLoad
    status: str = "ok"  # "ok", or "faulted": a node latched a fault or went to safe stop
    exit_codes: dict[str, int] = field(default_factory=dict)  # of the nodes
    record_errors: dict[str, str] = field(default_factory=dict)  # node -> ENOSPC ... FILE
    realtime: RealtimeInfo | None = None  # the misses beside the platform's; scheduling

    @property
    def faulted(self) -> bool:
        return self.status != "ok"

    @property
    def n_steps(self) -> int:
        return self.run.n_steps

    @property
    def metrics(self) -> Metrics:
        return self.run.metrics

    def to_json(self) -> dict[str, Any]:
        out = self.run.to_json()
        for f in dataclasses.fields(self)[1:]:
            value = getattr(self, f.name)
            out[f.name] = value.to_json() if hasattr(value, "to_json") else jsonable(value)
        return out
