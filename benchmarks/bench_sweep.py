"""Sweep throughput: scenarios per second in parallel against one by one, same run.

    python benchmarks/bench_sweep.py [--duration 20] [--workers N]
"""

from __future__ import annotations

import argparse
import os
import time

from controller.analysis.sweep import run_sweep
from controller.bench.scenario import Scenario
from controller.law.params import ControllerParams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    base = Scenario(task="sine", controller="adaptive", duration=args.duration,
                    params=ControllerParams())
    gammas, amps = [1.0, 10.0, 100.0], [0.0, 0.005, 0.01, 0.02]
    n = len(gammas) * len(amps)
    t0 = time.perf_counter()
    serial = run_sweep(base, gammas, amps, 2.0, workers=1)
    t_serial = time.perf_counter() - t0
    t0 = time.perf_counter()
    parallel = run_sweep(base, gammas, amps, 2.0, workers=args.workers)
    t_par = time.perf_counter() - t0
    same = serial == parallel
    print(f"sweep: {n} scenarios of {args.duration:g} s (sine, adaptive, gamma x p.e.)")
    print(f"  one by one : {t_serial:7.2f} s  {n / t_serial:6.2f} scenarios/s")
    print(f"  {args.workers} workers  : {t_par:7.2f} s  {n / t_par:6.2f} scenarios/s")
    print(f"  speed-up   : {t_serial / t_par:7.2f}x on {os.cpu_count()} cores; "
          f"identical results: {same}")


if __name__ == "__main__":
    main()
