"""Plant stepper speed and accuracy against scipy Radau, measured in the same run.

    python benchmarks/bench_plant.py [--task ramp] [--duration 100] [--rate 1000]

Prints: closed-loop wall time with the ROS3P stepper and with Radau (rtol 1e-9), their
ratio, the real-time factor, the stepper alone replaying the same force sequence, and the
max position difference between the two runs. Targets: >= 50x faster than
Radau, >= 100x real time, within 1e-4 m.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.bench.closed_loop import run_closed_loop
from controller.law.pid import PID
from controller.law.reference import Reference, task
from plant_emulator.plant.radau import RadauPlant
from plant_emulator.plant.stepper import Plant, PlantState


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="ramp")
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()
    dt = 1.0 / args.rate
    ref = Reference(task(args.task))

    plant = Plant()
    t0 = time.perf_counter()
    ours = run_closed_loop(PID(dt=dt), plant, ref, args.duration)
    t_ours = time.perf_counter() - t0

    # the stepper alone, replaying the recorded force sequence
    forces = ours["u"].tolist()
    replay = Plant()
    s = PlantState()
    t0 = time.perf_counter()
    for u in forces:
        s = replay.advance(s, u, dt)
    t_step = time.perf_counter() - t0

    t0 = time.perf_counter()
    radau = run_closed_loop(PID(dt=dt), RadauPlant(), ref, args.duration)
    t_radau = time.perf_counter() - t0

    dx = float(np.max(np.abs(ours["x"] - radau["x"])))
    n = len(forces)
    print(f"task {args.task}, {args.duration:g} s at {args.rate:g} Hz ({n} periods), PID loop")
    print(f"  ROS3P closed loop : {t_ours:8.3f} s  ({args.duration / t_ours:7.1f}x real time)")
    print(f"  ROS3P stepper only: {t_step:8.3f} s  ({1e6 * t_step / n:6.2f} us/period, "
          f"{args.duration / t_step:7.1f}x real time, "
          f"{replay.steps / n:.2f} internal steps/period)")
    print(f"  Radau closed loop : {t_radau:8.3f} s  ({args.duration / t_radau:7.2f}x real time)")
    print(f"  speed-up vs Radau : {t_radau / t_ours:8.1f}x (closed loop), "
          f"{t_radau / t_step:.1f}x (stepper only)")
    print(f"  max |x - x_radau| : {dx:.3e} m (bound 1e-4 m)")


if __name__ == "__main__":
    main()
