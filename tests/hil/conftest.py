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

Rates: ``FRICTION_HIL_RATE`` [Hz]; default 250 natively and 10 in the guest, where
Python runs about 16-30x slower under TCG on one vCPU and the vCPU itself stalls for up
to ~30 ms when the host is busy (measured: 100 Hz gives 3-13 % late cycles there).
1 kHz figures come from benchmarks/bench_hil.py (native).

The guest measures its pace (`pace.seconds`, against the host's figure that
tools/run_hil_tests.sh passes in ``FRICTION_HIL_HOST_PACE_S``): a guest slower than
`GUEST_SLOWDOWN_REF` times the host runs the real-time tests at a proportionally lower
rate (every window in cycles widens with it) and says so at the start and the end of its
output, rather than failing on a slow machine. Lockstep runs need no scaling: their
outcome does not depend on speed. In the guest each test's outcome and time is printed
as it ends (the run's progress).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from controller.bus.transport import BusSetup, TransportError, select_transport

IN_GUEST = Path("/run/vcan-vm").is_dir()
GUEST_RATE_HZ = 10.0  # 25 Hz failed the loop budget with the native run beside the guest
#: Above this slowdown (by `pace`) the real-time tests step down from GUEST_RATE_HZ. A
#: quiet guest measured 19.6x and about 30x against a quiet host (whose figure varies,
#: 0.016-0.026 s); at 10 Hz both profiles had 0 misses of 1000 there, with the native HIL
#: run beside the guest, and at 25 Hz the CiA 402 one failed its loop budget.
GUEST_SLOWDOWN_REF = 40.0
#: Rates a slower guest steps down to (their periods are whole milliseconds: CiA 402's
#: interpolation period and the heartbeats stay exact), 8 Hz at the least: the real-time
#: tests' 1000-cycle ramp at 2 cm/s needs 2.5 m there, and the harness' +-3 m window would
#: not hold it at 5 Hz (refused at tick 0).
GUEST_RATES_HZ = (10.0, 8.0)


@dataclass(frozen=True)
class GuestPace:
    """How much slower the guest runs Python than the host, and the rate it implies."""

    host_s: float | None
    guest_s: float

    @property
    def slowdown(self) -> float | None:
        return self.guest_s / self.host_s if self.host_s else None

    @property
    def rate_hz(self) -> float:
        slow = self.slowdown
        if slow is None or slow <= GUEST_SLOWDOWN_REF:
            return GUEST_RATE_HZ
        want = GUEST_RATE_HZ * GUEST_SLOWDOWN_REF / slow
        return next((r for r in GUEST_RATES_HZ if r <= want), GUEST_RATES_HZ[-1])

    def describe(self, rate_hz: float, forced: bool) -> str:
        slow = self.slowdown
        if slow is None:
            head = (f"vcan0 guest: pace {self.guest_s:.3f} s (no host figure in "
                    "FRICTION_HIL_HOST_PACE_S to compare)")
        else:
            head = (f"vcan0 guest: Python runs {slow:.1f}x slower than on the host (pace "
                    f"{self.guest_s:.3f} s vs {self.host_s:.3f} s)")
        if forced:
            return f"{head}; real-time tests at {rate_hz:g} Hz (FRICTION_HIL_RATE)"
        if rate_hz < GUEST_RATE_HZ:
            return (f"{head}: slower than {GUEST_SLOWDOWN_REF:g}x, so the real-time tests "
                    f"run at {rate_hz:g} Hz instead of {GUEST_RATE_HZ:g} Hz (their cycle "
                    "windows widen with the period)")
        return f"{head}; real-time tests at {rate_hz:g} Hz"


def _guest_pace() -> GuestPace | None:
    if not IN_GUEST:
        return None
    from pace import seconds

    host = os.environ.get("FRICTION_HIL_HOST_PACE_S")
    return GuestPace(float(host) if host else None, seconds(tries=3, best=False))


PACE = _guest_pace()

#: In the guest (the HIL machine, thrown away after the run) the kernel's softirq threads
#: go to SCHED_FIFO at this priority, above the nodes' 10 and below the sentinels' 99, as
#: real-time set-ups of a stock (non-PREEMPT_RT) kernel do: frame delivery on vcan0 runs
#: in softirq context, and when it overruns (often under TCG) the rest is deferred to
#: ksoftirqd, a SCHED_OTHER thread that waits behind every other task. Both nodes then
#: stall together while the sentinels see a free CPU (CI: ticks 3-9 of a 10 Hz run up to
#: 216 ms late, no platform gap over them).
SOFTIRQ_PRIORITY = 50


def _softirq_threads_to_fifo() -> str:
    """ksoftirqd/N -> SCHED_FIFO SOFTIRQ_PRIORITY; what was done, in words."""
    done, failed = [], []
    for comm in Path("/proc").glob("[0-9]*/comm"):
        try:
            name = comm.read_text().strip()
        except OSError:
            continue
        if not name.startswith("ksoftirqd/"):
            continue
        try:
            os.sched_setscheduler(int(comm.parent.name), os.SCHED_FIFO,
                                  os.sched_param(SOFTIRQ_PRIORITY))
            done.append(name)
        except OSError as exc:
            failed.append(f"{name}: {exc.strerror}")
    return (f"guest: {', '.join(done) or 'no ksoftirqd'} at SCHED_FIFO {SOFTIRQ_PRIORITY}"
            + (f" (failed: {'; '.join(failed)})" if failed else ""))


SOFTIRQ_NOTE = _softirq_threads_to_fifo() if IN_GUEST and os.geteuid() == 0 else ""
_START = time.monotonic()


@dataclass(frozen=True)
class HilEnv:
    """Where and how fast the suite runs."""

    setup: BusSetup
    rate_hz: float
    where: str  # "guest" or "native"
    rt_priority: int  # SCHED_FIFO priority for the nodes (root), else 0

    def rt_args(self) -> list[str]:
        return ["--rt-priority", str(self.rt_priority)]  # 0 explicitly: the default is auto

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
    forced = os.environ.get("FRICTION_HIL_RATE")
    default_rate = PACE.rate_hz if PACE is not None else 250.0
    rate = float(forced) if forced else default_rate
    if PACE is not None:
        _NOTES.append(PACE.describe(rate, bool(forced)))
    rt = int(os.environ.get("FRICTION_HIL_RT_PRIORITY", 10 if os.geteuid() == 0 else 0))
    return HilEnv(setup, rate, "guest" if IN_GUEST else "native", rt)


@pytest.fixture
def transport(hil_env: HilEnv) -> str:
    """The transport kind for HilConfig / Session (the one hil_env prepared)."""
    return hil_env.setup.kind


_NOTES: list[str] = []


def pytest_report_header(config: pytest.Config) -> list[str]:
    if PACE is None:
        return []
    forced = os.environ.get("FRICTION_HIL_RATE")
    return [PACE.describe(float(forced) if forced else PACE.rate_hz, bool(forced)),
            *([SOFTIRQ_NOTE] if SOFTIRQ_NOTE else [])]


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """In the guest: one line per finished test (its outcome, time, the run's elapsed
    time), so a slow run shows where it is."""
    if not IN_GUEST or (report.when != "call" and not report.failed):
        return
    print(f"\n[guest {time.monotonic() - _START:6.0f} s] {report.nodeid} "
          f"{report.when} {report.outcome} in {report.duration:.1f} s", flush=True)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    from hil_helpers import REPORT

    if REPORT or _NOTES:
        terminalreporter.section("HIL figures")
        for line in [*_NOTES[:1], *([SOFTIRQ_NOTE] if SOFTIRQ_NOTE else []), *REPORT]:
            terminalreporter.write_line(line)
