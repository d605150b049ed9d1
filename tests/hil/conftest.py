"""The HIL suite: node processes on a real bus.

Runs where a CAN socket opens: natively on SocketCAN ``vcan0`` (created when missing and
root), or inside the QEMU guest of tools/vcan_vm.py (``tools/run_hil_tests.sh`` picks).
``FRICTION_HIL_TRANSPORT=udp-loopback`` runs it natively on python-can's udp_multicast
confined to lo in a private network namespace (this pytest process moves into it).
Without a usable bus every test errors (it never skips). As root the nodes run with
SCHED_FIFO priority 10 (``FRICTION_HIL_RT_PRIORITY``; 0 = normal scheduling), so other
load on the machine does not eat their deadlines, and real-time runs start stall
sentinels at SCHED_FIFO 99 (`controller.bench.stall_sentinel`) that tell the loop's misses from
those during platform stalls.

Rates: ``FRICTION_HIL_RATE`` [Hz]; default 250 natively and 25 in the guest, where
Python runs about 16-30x slower under TCG on one vCPU and the vCPU itself stalls for up
to ~30 ms when the host is busy (measured: 100 Hz gives 3-13 % late cycles there).
1 kHz figures come from benchmarks/bench_hil.py (native).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from controller.bus.transport import BusSetup, TransportError, select_transport

IN_GUEST = Path("/run/vcan-vm").is_dir()


@dataclass(frozen=True)
class HilEnv:
    """Where and how fast the suite runs."""

    setup: BusSetup
    rate_hz: float
    where: str  # "guest" or "native"
    rt_priority: int  # SCHED_FIFO priority for the nodes (root), else 0

    def rt_args(self) -> list[str]:
        return ["--rt-priority", str(self.rt_priority)] if self.rt_priority else []

    @property
    def transport(self) -> str:
        return self.setup.kind


@pytest.fixture(scope="session")
def hil_env() -> HilEnv:
    kind = os.environ.get("FRICTION_HIL_TRANSPORT", "socketcan")
    try:
        setup = select_transport(kind, os.environ.get("FRICTION_HIL_CHANNEL", "vcan0"))  # type: ignore[arg-type]
    except TransportError as exc:
        pytest.fail(f"tests/hil need a CAN bus: {exc}. Run tools/run_hil_tests.sh (it uses "
                    "a QEMU guest with vcan0 when this kernel has no SocketCAN), or set "
                    "FRICTION_HIL_TRANSPORT=udp-loopback.", pytrace=False)
    default_rate = 25.0 if IN_GUEST else 250.0
    rate = float(os.environ.get("FRICTION_HIL_RATE", default_rate))
    rt = int(os.environ.get("FRICTION_HIL_RT_PRIORITY", 10 if os.geteuid() == 0 else 0))
    return HilEnv(setup, rate, "guest" if IN_GUEST else "native", rt)


@pytest.fixture
def transport(hil_env: HilEnv) -> str:
    """The transport kind for HilConfig / Session (the one hil_env prepared)."""
    return hil_env.setup.kind


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    from hil_helpers import REPORT

    if REPORT:
        terminalreporter.section("HIL figures")
        for line in REPORT:
            terminalreporter.write_line(line)
