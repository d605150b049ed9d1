"""The identification experiments through the HIL against the
emulated drive of each profile, at 1 kHz, beside the offline run of the same plan (the
baseline, measured in the same run).

    python benchmarks/bench_identify.py [--transport auto] [--profiles cia402,friction-hil]
        [--modes lockstep,realtime] [--full]

Prints, per profile and mode, the wall time, the ratio to real time and the errors of the
identified parameters against the true ones (the example axis: m = 2.5 kg, alpha0 = 0.6 N,
alpha1 = 0.9 N, v0 = 3 mm/s, b = 1.2 N s/m). In real time the drive holds the last command
on a deadline miss, so the record differs from the offline one: the errors say how much.
--full runs the default plan (58 s) instead of the short one (31 s).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from controller.analysis.identify_fit import identify
from controller.bench.identify_hil import IdentifyHilError, run_identify_hil
from controller.bench.identify_run import run_identification
from controller.law.experiments import IdentifySettings, Window, plan_experiments
from plant_emulator.plant.params import PlantParams

AXIS = PlantParams(m=2.5, alpha0=0.6, alpha1=0.9, v0=3e-3, b=1.2)
SHORT = IdentifySettings(n_speeds=6, ramp_rate=4.0, rest=0.2, presliding_periods=3)
NAMES = ("m", "alpha0", "alpha1", "v0", "b", "sigma0")


def errors(r) -> str:  # type: ignore[no-untyped-def]
    st = r.stribeck
    got = {"m": r.mass, "alpha0": st and st.alpha0, "alpha1": st and st.alpha1,
           "v0": st and st.v0, "b": st and st.b, "sigma0": r.sigma0}
    return "  ".join(f"{k} {100 * (got[k].value / getattr(AXIS, k) - 1):+6.2f} %"
                     if got[k] is not None else f"{k} --" for k in NAMES)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--transport", default="auto")
    ap.add_argument("--profiles", default="cia402,friction-hil")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--modes", default="lockstep,realtime",
                    help="HIL modes (lockstep, realtime); the offline run is always made")
    a = ap.parse_args()
    modes = a.modes.split(",")
    bad = [m for m in modes if m not in ("lockstep", "realtime")]
    if bad:
        ap.error(f"--modes takes lockstep and realtime (offline is the baseline, always "
                 f"run), not {', '.join(bad)}")
    plan = plan_experiments(Window(force_limit=4.0), None if a.full else SHORT, dt=1e-3)
    print(f"plan: {len(plan.segments)} moves, {plan.duration:.1f} s at 1 kHz")
    for profile in a.profiles.split(","):
        t0 = time.perf_counter()
        trace, _, info = run_identification(plan, AXIS, profile)
        wall = time.perf_counter() - t0
        r = identify(trace.columns, plan, info.delay, info.encoder)
        print(f"{profile:12s} offline   wall {wall:6.1f} s ({plan.duration / wall:5.1f}x real "
              f"time)  {errors(r)}")
        for mode in modes:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                try:
                    cols, delay, enc, fault = run_identify_hil(plan, AXIS, profile, mode,
                                                               Path(tmp), a.transport)
                except IdentifyHilError as exc:
                    print(f"{profile:12s} {mode:9s} could not run: {exc}")
                    continue
                wall = time.perf_counter() - t0
                r = identify(cols, plan, delay, enc)
                late = ""
                if mode == "realtime":
                    import numpy as np

                    from controller.bench.hil_results import read_record
                    drive = read_record(Path(tmp) / "hil" / "drive.csv")
                    late = f", {int(np.sum(drive['late']))} late ticks"
            print(f"{profile:12s} {mode:9s} wall {wall:6.1f} s ({plan.duration / wall:5.2f}x "
                  f"real time{late})  {errors(r)}"
                  + (f"  FAULT {fault}" if fault else "")
                  + (f"  problems: {r.problems}" if r.problems else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
