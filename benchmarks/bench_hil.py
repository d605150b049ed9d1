"""HIL timing at the reference rate: drive emulator and controller as processes on a bus,
this project's frames and CiA 402 cyclic synchronous torque in the same run.

    python benchmarks/bench_hil.py [--duration 60] [--rate 1000] [--transport auto]
        [--drive both|friction-hil|cia402] [--rt-priority auto] [--task ramp]
        [--controller static] [--out out/bench_hil]

Runs one real-time HIL scenario per drive profile (`controller.bench.hil.run_hil`), one
after the other, on the best transport here
(vcan0 if the kernel has SocketCAN, else udp_multicast on loopback in a private network
namespace) and prints: deadline misses, turnaround (FEEDBACK received -> FORCE_CMD sent)
p50 / p99 / p99.9 / max, compute time and wake-up lateness, the loop round trip seen by
the drive, CPU per node (getrusage of each process) and the bus load of the frame
schedule (`controller.bus.busload`) next to the frames actually logged. The nodes run
SCHED_FIFO 10 with memory locked where the user may (--rt-priority auto, the nodes'
default; 0 = normal scheduling). With --sentinel, stall sentinels (one
per CPU, SCHED_FIFO 99, `controller.bench.stall_sentinel`) split the misses into those of the
loop and those during platform stalls (every CPU unavailable at once); off by default,
since their wake-ups perturb the loop being measured (here about twice the misses).
"""

from __future__ import annotations

import argparse
import os
import sys

from controller.bench.hil import run_hil
from controller.bench.profiles import HilConfig
from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args
from controller.runtime.realtime import parse_priority
from controller.runtime.timing import LatencyStats


def _row(name: str, st: LatencyStats) -> str:
    return f"{name:<28}" + "".join(f"{k:>7} {getattr(st, k):>8.1f}"
                                   for k in ("p50", "p99", "p99_9", "max"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_scenario_arguments(ap, duration=60.0, task="ramp")
    ap.set_defaults(controller="static")
    ap.add_argument("--transport", default="auto", choices=("auto", "socketcan",
                                                            "udp-loopback"))
    ap.add_argument("--rt-priority", type=parse_priority, default=None,
                    metavar="auto|P")
    ap.add_argument("--stale-cycles", type=int, default=50,
                    help="controller stale latch (a host stall longer than this ends the run)")
    ap.add_argument("--sentinel", action="store_true",
                    help="stall sentinels attribute the misses (they perturb the loop)")
    ap.add_argument("--drive", default="both", choices=("both", "friction-hil", "cia402"),
                    help="the drive profile(s) to run (both: one after the other)")
    ap.add_argument("--out", default="out/bench_hil")
    args = ap.parse_args(argv)
    s = scenario_from_args(args)
    profiles = ("friction-hil", "cia402") if args.drive == "both" else (args.drive,)
    rows = []
    for profile in profiles:
        cfg = HilConfig(s, "realtime", args.transport, stale_cycles=args.stale_cycles,
                        cmd_timeout_cycles=args.stale_cycles, rt_priority=args.rt_priority,
                        plot=False, sentinel=args.sentinel,
                        timeout=3 * s.duration + 120, drive=profile)
        res = run_hil(cfg, f"{args.out}/{profile}",
                      notice=lambda m: print(m, file=sys.stderr))
        print(f"=== drive profile {profile}")
        report(res, s, args)
        rows.append((profile, res.summary))
    if len(rows) > 1:
        print(f"\nside by side ({s.duration:g} s at {s.rate_hz:g} Hz each, same machine, "
              "same run):")
        print(f"  {'profile':<14}{'misses':>8}{'%':>8}{'p50':>7}{'p99':>7}{'p99.9':>7}"
              f"{'max':>8}  CPU drive / controller   bus @1M")
        for profile, m in rows:
            t = m.turnaround_us
            cpu = [(getattr(m.cpu, n).user_s + getattr(m.cpu, n).sys_s)
                   / getattr(m.cpu, n).loop_s for n in ("drive", "controller")]
            print(f"  {profile:<14}{m.deadline_misses:>8}"
                  f"{100 * m.deadline_miss_fraction:>8.3f}{t.p50:>7.0f}{t.p99:>7.0f}"
                  f"{t.p99_9:>7.0f}{t.max:>8.0f}  {100 * cpu[0]:5.1f} % / "
                  f"{100 * cpu[1]:5.1f} %      {100 * m.bus_load.load_1M:5.1f} %")
    return 0


def report(res, s, args) -> None:  # type: ignore[no-untyped-def]
    m = res.summary
    print(f"HIL {m.hil.mode} on {m.hil.bus} ({m.hil.transport}), "
          f"{s.task}/{s.controller}, {m.n_steps} cycles at {s.rate_hz:g} Hz "
          f"({s.duration:g} s), {os.cpu_count()} CPUs")
    if m.realtime is not None:
        print(m.realtime.scheduling_text())
    print(f"deadline misses: {m.deadline_misses} ({100 * m.deadline_miss_fraction:.3f} %)"
          f", first late ticks {m.late_ticks[:8]}")
    a, st = m.miss_attribution, m.platform_stalls
    if a.available:
        sent = "; ".join(f"CPU {x['cpu']} p99 {x['lateness_us']['p99']:.0f} max "
                         f"{x['lateness_us']['max']:.0f} us" for x in st.sentinels)
        print(f"  by the loop {len(a.loop)}, in platform stalls {len(a.platform)} "
              f"(stall sentinels SCHED_FIFO 99: {st.intervals} stalls on all CPUs at once, "
              f"max {st.ms_max:.2f} ms; sentinel lateness {sent})")
    else:
        print(f"  not attributed: {a.reason}")
    print("latencies [us]:")
    print(_row("  turnaround (controller)", m.turnaround_us))
    print(_row("  compute (controller)", m.compute_us.controller))
    print(_row("  compute (drive)", m.compute_us.drive))
    print(_row("  wake-up lateness (drive)", m.wakeup_lateness_us))
    print(_row("  loop round trip (drive)", m.loop_rtt_us))
    print("CPU per node (user + sys over the node's lifetime):")
    for node in ("drive", "controller", "logger"):
        c = getattr(m.cpu, node)
        busy = c.user_s + c.sys_s
        print(f"  {node:<12} {busy:7.2f} s = {100 * busy / c.loop_s:5.1f} % of its "
              f"{c.loop_s:.1f} s")
    b = m.bus_load
    print(f"bus load of the schedule: {b.bits_per_cycle:.1f} bits/cycle (worst-case "
          f"stuffing) = {100 * b.load_500k:.1f} % at 500 kbit/s, {100 * b.load_1M:.1f} % "
          f"at 1 Mbit/s; logged {b.frames_logged} frames = {b.frames_per_s_logged:.0f}/s")
    f = m.frames
    d, c = f.drive, f.controller
    print(f"frames rejected / lost: drive {d.rejected_total if d else '-'} / "
          f"{d.lost if d else '-'}, controller {c.rejected_total if c else '-'} / "
          f"{c.lost if c else '-'}")
    print(f"faults: controller {[(e.fault, e.tick) for e in m.faults.controller]}"
          f", drive {m.faults.drive}")
    print(f"tracking (second half): max |e| {100 * m.metrics.max_abs_error_m:.4f} cm, "
          f"rms {100 * m.metrics.rms_error_m:.4f} cm; outputs in {res.out}/")


if __name__ == "__main__":
    sys.exit(main())
