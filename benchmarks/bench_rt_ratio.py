"""The loop's deadline misses against the platform's, in one run: cyclictest, then both drive
profiles at 1 kHz with the stall sentinels beside them.

    python benchmarks/bench_rt_ratio.py [--duration 20] [--rate 1000] [--transport auto]
        [--drive both|friction-hil|cia402] [--out out/bench_rt_ratio]

1. The platform alone: Debian rt-tests' ``cyclictest -m -p 99 -i <period> -t <CPUs> -a
   -D <duration>`` where it is installed (``apt-get install rt-tests``) and the user may
   run it at SCHED_FIFO 99, else the stall sentinel (`controller.bench.stall_sentinel`)
   at a period of one loop period on every CPU for as long. Printed: wake-ups, mean and
   max latency, and the share of wake-ups later than 1 ms and 2 ms: what a loop that
   does nothing but wake would miss.
2. Each drive profile, one after the other: a real-time HIL run (ramp, static
   compensator; `controller.bench.hil.run_hil`) with the defaults a user gets: both nodes
   at SCHED_FIFO 10 with memory locked where allowed (``--rt-priority auto``) and the stall
   sentinels (SCHED_FIFO 99, one per CPU) beside it. Printed: misses, split into those of
   the loop and those in platform stalls (every CPU stalled at once), the platform's gaps
   over the same window, and two ratios: loop / platform (the sentinels' split, same
   window) and the miss share against the platform's (step 1) share of wake-ups later
   than one period (1 ms at 1 kHz).

Target: loop misses at most twice the platform's on a quiet machine of this
kind (2 cores, no SocketCAN: udp_multicast on loopback), at 1 kHz, both profiles.

Measured 2026-12-17 on this 2-core machine (udp loopback, 1 kHz, 20 s each, ramp /
static compensator), the machine SHARED with other agents' test runs (load average 6-7),
so not the quiet figure the target is about:

    platform (cyclictest -m -p 99 -i 1000 -t 2 -a -D 20 -q): 39992 wake-ups, mean 18 us,
        max 2196 us; over 1 ms 7 (0.018 %), over 2 ms 1 (0.003 %)
    friction-hil: misses 71 of 20000 (0.355 %): 63 by the loop, 8 in platform stalls; the
        platform: 2 gaps over 20.8 ms; loop / platform 7.88; misses / cyclictest 20.28
    cia402: misses 50 of 20000 (0.250 %): 50 by the loop, 0 in platform stalls; the
        platform: 1 gaps over 1.4 ms; loop / platform inf (platform 0); misses /
        cyclictest 14.28

(nodes SCHED_FIFO 10 with memory locked, 22-24 MiB resident each). An earlier 10 s run
under the same load: cyclictest 0.135 % over 1 ms (max 8.7 ms); own frames 4.03 % (295
by the loop, 108 in platform stalls: ratio 2.73), CiA 402 0.100 % (10 by the loop).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from controller.bench.hil import run_hil
from controller.bench.processes import child_env
from controller.bench.profiles import HilConfig
from controller.bench.stall_sentinel import PRIORITY, read_gaps
from controller.bench.summary import HilSummary
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args
from controller.runtime import realtime


@dataclass(frozen=True)
class Platform:
    """The platform alone: wake-ups and how many were later than 1 ms and 2 ms."""

    how: str
    wakes: int
    mean_us: float
    max_us: float
    over_1ms: int
    over_2ms: int

    def share(self, n: int) -> float:
        return n / self.wakes if self.wakes else math.nan

    def text(self) -> str:
        return (f"platform ({self.how}): {self.wakes} wake-ups, mean {self.mean_us:.0f} us, "
                f"max {self.max_us:.0f} us; over 1 ms {self.over_1ms} "
                f"({100 * self.share(self.over_1ms):.3f} %), over 2 ms {self.over_2ms} "
                f"({100 * self.share(self.over_2ms):.3f} %)")


def _cpus() -> list[int]:
    return sorted(os.sched_getaffinity(0))


def cyclictest(seconds: float, period_us: int, out: Path) -> Platform:
    """``cyclictest -m -p 99 -i PERIOD -t N -a -D S`` (N: this process' CPUs); its JSON."""
    n = len(_cpus())
    out.mkdir(parents=True, exist_ok=True)
    js = out / "cyclictest.json"
    hist_us = 4000  # latencies beyond it count as overflows: over 2 ms either way
    cmd = ["cyclictest", "-m", "-p", str(PRIORITY), "-i", str(period_us), "-t", str(n), "-a",
           "-D", f"{seconds:g}", "-q", "-h", str(hist_us), f"--json={js}"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, timeout=seconds + 60)
    data = json.loads(js.read_text())
    wakes = over1 = over2 = 0
    mean_sum, peak = 0.0, 0.0
    for t in data["thread"].values():
        hist = {int(k): int(v) for k, v in t["histogram"].items()}
        cycles = int(t["cycles"])
        overflow = cycles - sum(hist.values())
        wakes += cycles
        over1 += overflow + sum(v for k, v in hist.items() if k > 1000)
        over2 += overflow + sum(v for k, v in hist.items() if k > 2000)
        mean_sum += float(t["avg"]) * cycles
        peak = max(peak, float(t["max"]))
    return Platform(" ".join(cmd[:-3]), wakes, mean_sum / wakes if wakes else math.nan, peak,
                    over1, over2)


def sentinel_platform(seconds: float, period_us: int, out: Path) -> Platform:
    """The stall sentinel alone on every CPU, a wake-up every period, for `seconds`."""
    out.mkdir(parents=True, exist_ok=True)
    procs = []
    for cpu in _cpus():
        files = [out / f"platform-cpu{cpu}.{ext}" for ext in ("csv", "json", "ready")]
        files[2].unlink(missing_ok=True)
        procs.append((subprocess.Popen(
            [sys.executable, "-m", "controller", "sentinel", "--cpu", str(cpu), "--period-us",
             str(period_us), "--threshold-us", "1000", "--out", str(files[0]), "--summary",
             str(files[1]), "--ready", str(files[2])], env=child_env()), files))
    end = time.monotonic() + 120
    while not all(f[2].exists() for _, f in procs) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(seconds)
    wakes = over1 = over2 = 0
    mean_sum, peak = 0.0, 0.0
    for proc, files in procs:
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
        s = json.loads(files[1].read_text())
        late = [(b - a) / 1e3 for a, b in read_gaps(files[0])]  # us, every one over 1 ms
        wakes += s["wakes"]
        over1 += len(late)
        over2 += sum(1 for x in late if x > 2000)
        mean_sum += s["lateness_us"]["p50"] * s["wakes"]  # the median stands in for a mean
        peak = max(peak, s["lateness_us"]["max"])
    return Platform(f"stall sentinel SCHED_FIFO {PRIORITY}, {period_us} us, {len(procs)} CPUs "
                    "(cyclictest not available; mean: the median)", wakes,
                    mean_sum / wakes if wakes else math.nan, peak, over1, over2)


def _ratio(a: float, b: float) -> str:
    if b == 0:
        return "inf (platform 0)" if a else "0/0 (no misses at all)"
    return f"{a / b:.2f}"


def profile_lines(name: str, m: HilSummary, platform: Platform) -> list[str]:
    rt = m.realtime
    assert rt is not None
    sched = rt.scheduling_text()
    lines = [f"=== {name}: {rt.text()}", f"  {sched}"]
    t = m.turnaround_us
    lines.append(f"  turnaround us p50 {t.p50:.0f} p99 {t.p99:.0f} max {t.max:.0f}; "
                 f"wake-up lateness (drive) p99 {m.wakeup_lateness_us.p99:.0f} us"
                 + ("; FAULTED" if m.faulted else ""))
    if rt.loop_misses is not None:
        lines.append(f"  ratio loop / platform (sentinels, same window): "
                     f"{_ratio(rt.loop_misses, rt.platform_misses or 0)}")
    lines.append(f"  ratio misses / the platform's share over one period: "
                 f"{_ratio(rt.miss_fraction, platform.share(platform.over_1ms))} "
                 f"({100 * rt.miss_fraction:.3f} % against "
                 f"{100 * platform.share(platform.over_1ms):.3f} %)")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scenario_arguments(ap, duration=20.0, task="ramp")
    ap.set_defaults(controller="static")
    ap.add_argument("--transport", default="auto", choices=("auto", "socketcan",
                                                            "udp-loopback"))
    ap.add_argument("--drive", default="both", choices=("both", "friction-hil", "cia402"))
    ap.add_argument("--stale-cycles", type=int, default=50,
                    help="controller stale latch (a host stall longer than this ends a run)")
    ap.add_argument("--out", default="out/bench_rt_ratio")
    args = ap.parse_args(argv)
    s = scenario_from_args(args)
    period_us = round(1e6 / s.rate_hz)
    out = Path(args.out)
    top = realtime.plan(PRIORITY, False, realtime.Privileges.of_process())
    if shutil.which("cyclictest") and top.priority == PRIORITY:
        platform = cyclictest(s.duration, period_us, out)
    else:
        platform = sentinel_platform(s.duration, period_us, out)
    print(platform.text(), flush=True)
    profiles = ("friction-hil", "cia402") if args.drive == "both" else (args.drive,)
    for profile in profiles:
        cfg = HilConfig(s, "realtime", args.transport, stale_cycles=args.stale_cycles,
                        cmd_timeout_cycles=args.stale_cycles, plot=False,
                        timeout=3 * s.duration + 120, drive=profile)
        res = run_hil(cfg, out / profile, notice=lambda m: print(m, file=sys.stderr))
        print("\n".join(profile_lines(profile, res.summary, platform)), flush=True)
    print(f"({os.cpu_count()} CPUs, {s.rate_hz:g} Hz, {s.duration:g} s each, "
          f"{s.task}/{s.controller}; outputs in {out}/)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
