"""The thesis' tasks through the CiA 402 profile, against the offline bench, in one run.

    python benchmarks/bench_thesis_cia402.py [--duration 30] [--rate 1000] [--transport auto]
        [--skip-hil]

Task 1 (ramp) with 1 cm 2 Hz p.e. and the step with 2 cm 5 Hz, adaptive compensator, 1 kHz:
tracking over the second half (max |e|, rms e to the nominal trajectory, stick fraction)
offline without a wire, offline through this project's frames (`WireModel.can`),
offline through CST (`WireModel.cia402`: increments, per mille torque, one period of
delay), then ``friction-hil hil --drive cia402`` in lockstep (which must equal the
offline CST row bit for bit) and in real time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from controller.bench.closed_loop import WireModel, run_closed_loop
from controller.bench.hil import run_hil
from controller.bench.metrics import summarize
from controller.bench.profiles import HilConfig
from controller.bench.scenario import Scenario
from controller.fixed.registry import build_controller
from controller.law.reference import Tone
from controller.node import Limits
from plant_emulator.plant.stepper import Plant

TASKS = (("ramp", Tone(0.01, 2.0)), ("step", Tone(0.02, 5.0)))
LIMITS = Limits(force=40.0, x_min=-3.9, x_max=3.9, v_max=3.9)


def offline(s: Scenario, wire: WireModel | None):  # -> Metrics
    tr = run_closed_loop(build_controller(s.control), Plant(s.plant), s.control.reference(),
                         s.duration, wire=wire)
    return summarize(tr), tr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="s (default 30)")
    ap.add_argument("--rate", type=float, default=1000.0,
                    help="loop rate in Hz (default 1000, the thesis' 1 ms)")
    ap.add_argument("--transport", default="auto",
                    choices=("auto", "socketcan", "udp-loopback"))
    ap.add_argument("--skip-hil", action="store_true", help="offline rows only")
    args = ap.parse_args()
    print(f"adaptive compensator, {args.rate:g} Hz, {args.duration:g} s; second half: "
          "max |e|, rms e [cm] to the nominal trajectory, stick fraction")
    for task, tone in TASKS:
        s = Scenario(task=task, controller="adaptive", duration=args.duration, rate_hz=args.rate,
                     pe=(tone,))
        cfg = HilConfig(s, "lockstep", args.transport, limits=LIMITS, plot=False,
                        drive="cia402")
        rows = [("offline, no wire", offline(s, None)[0]),
                ("offline, own frames", offline(s, WireModel.can())[0])]
        cst, cst_trace = offline(s, WireModel.cia402(cfg.scaling))
        rows.append(("offline, CST (1 period delay)", cst))
        exact = None
        if not args.skip_hil:
            with tempfile.TemporaryDirectory() as tmp:
                lock = run_hil(cfg, Path(tmp) / "lockstep", notice=lambda m: None)
                exact = all((lock.trace[c] == cst_trace[c]).all() for c in cst_trace.names)
                rows.append(("HIL cia402 lockstep", lock.summary.metrics))
                rt_cfg = HilConfig(s, "realtime", args.transport, limits=LIMITS, plot=False,
                                   drive="cia402")
                rt = run_hil(rt_cfg, Path(tmp) / "realtime", notice=lambda m: None)
                rows.append((f"HIL cia402 real time ({rt.summary.deadline_misses} late)",
                             rt.summary.metrics))
        print(f"\n{task} + p.e. {100 * tone.amplitude:g} cm @ {tone.hz:g} Hz")
        for name, m in rows:
            print(f"  {name:<36} max|e| {100 * m.max_abs_error_m:7.4f}  rms "
                  f"{100 * m.rms_error_m:7.4f}  stick {m.stick_fraction:6.4f}")
        if exact is not None:
            print(f"  lockstep equals the offline CST bench bit for bit: {exact}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
