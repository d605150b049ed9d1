"""A HIL run's results: the nodes' records and summaries read back and joined by tick
into the offline bench's `Trace`, the timing table, the run's `HilSummary` (misses and
their attribution to the loop or the platform, frames, faults, CPU, bus load) and the
offline replay a run must equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.bench.closed_loop import (
    TRACE_COLUMNS,
    WIRE_COLUMNS,
    Trace,
    WireModel,
    run_closed_loop,
    write_trace_csv,
)
from controller.bench.frame_logger import LoggerSummary
from controller.bench.processes import LOG_FILE, HilError, record_errors
from controller.bench.profiles import HilConfig
from controller.bench.scenario import Scenario, run_summary
from controller.bench.stall_sentinel import (
    Attribution,
    attribute_misses,
    disturbed_ticks,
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
from controller.bus.report import NodeSummary
from controller.bus.transport import BusSetup
from controller.fixed.registry import build_controller
from controller.node import BASE_COLUMNS, ControllerSummary
from controller.runtime.records import (
    from_jsonable,
    read_float_columns,
    read_json,
    write_csv,
    write_json,
)
from controller.runtime.timing import latency_stats
from plant_emulator.drives.own import DriveSummary
from plant_emulator.plant.stepper import Plant


def sentinel_files(out: Path, cpu: int) -> tuple[Path, Path]:
    """A stall sentinel's gaps (CSV) and summary (JSON) in a run's folder."""
    return out / f"sentinel-cpu{cpu}.csv", out / f"sentinel-cpu{cpu}.json"


@dataclass
class HilResult:
    """A run's trace, summary, folder and the two nodes' records (columns)."""

    trace: Trace
    summary: HilSummary
    out: Path
    drive: dict[str, np.ndarray]
    controller: dict[str, np.ndarray]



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
    bits = mean_bits_per_cycle(cfg.profile.schedule(cfg))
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
    per_cpu = [read_gaps(g) for g, _ in files]
    intervals = stalled_intervals(per_cpu)
    due = (drive["wake_ns"] - drive["lateness_ns"]).astype(np.int64)
    period = round(1e9 / cfg.scenario.rate_hz)
    platform, loop = attribute_misses(late, due, period, intervals)
    lengths = [b - a for a, b in intervals]
    stalls = PlatformStalls(True, "", cpus, len(intervals), sum(lengths) / 1e6,
                            max(lengths, default=0) / 1e6,
                            [read_json(s) for _, s in files if s.exists()])
    disturbed = disturbed_ticks(due, period, per_cpu)
    return Attribution(True, platform, loop, disturbed=disturbed), stalls, intervals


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
            stalled_ms, len(attribution.disturbed) if attribution.available else None),
    )
    write_results(trace, summary, out)
    return HilResult(trace, summary, out, drive, ctrl)


def write_results(trace: Trace, summary: HilSummary, out: Path) -> None:
    """trace.csv (as `friction-hil simulate` writes it) and summary.json."""
    write_trace_csv(out / "trace.csv", trace)
    write_json(out / "summary.json", summary)


def offline_replay(scenario: Scenario, applied: Sequence[int] | None = None,
                   scaling: AxisScaling | None = None,
                   answered: Sequence[bool] | None = None) -> Trace:
    """The offline bench through the wire model (`WireModel.can(applied)`, or with
    `scaling` `WireModel.cia402`: one period of delay unless `applied` says otherwise,
    no controller step where `answered` says the master had no sample): what a HIL run
    must equal."""
    s = scenario
    wire = WireModel.can(applied) if scaling is None else WireModel.cia402(scaling, applied,
                                                                           answered)
    return run_closed_loop(build_controller(s.control), Plant(s.plant), s.control.reference(),
                           s.duration, wire=wire)
