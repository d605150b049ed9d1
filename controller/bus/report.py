"""What every node on the bus reports at the end of a run (its JSON summary), besides its
per-cycle record: receive statistics, frames sent, compute time, CPU and wall time. The
controller node and the drive emulator extend it (`controller.node.ControllerSummary`,
`plant_emulator.drives.own.DriveSummary`); the harness reads them back typed. `realtime` is
the process' scheduling and memory lock as `controller.runtime.realtime.apply` got them
(the field's default reads them, so every node's summary carries them without each
node saying so; None: never applied)."""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.bus.rejects import RxStats
from controller.runtime import realtime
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
    realtime: realtime.Realtime | None = field(default_factory=realtime.current)
