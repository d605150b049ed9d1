"""What every node on the bus reports at the end of a run (its JSON summary), besides its
per-cycle record: receive statistics, frames sent, compute time, CPU and wall time. The
controller node and the drive emulator extend it (`controller.node.ControllerSummary`,
`plant_emulator.node.DriveSummary`); the harness reads them back typed."""

from __future__ import annotations

from dataclasses import dataclass

from controller.bus.receiver import RxStats
from controller.runtime.timing import LatencyStats


@dataclass(frozen=True)
class NodeSummary:
    node: str
    rate_hz: float
    stopped_early: bool
    final_mode: str
    rx: RxStats
    tx: dict[str, int]
    compute_us: LatencyStats
    cpu_user_s: float
    cpu_sys_s: float
    loop_s: float
    wall_s: float
