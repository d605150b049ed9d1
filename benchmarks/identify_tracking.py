"""The loop designed from the identified parameters against the thesis' design,
on the thesis' tasks (adaptive compensator with the thesis' p.e.: ramp and sine 1 cm at
2 Hz, step 2 cm at 5 Hz; 50 s, 1 kHz, offline), second-half max and rms error to the
nominal trajectory:

- thesis design on the thesis' plant (the reference);
- thesis defaults unchanged on the emulated axis;
- the design from `identify` (offline, CiA 402 wire) on the same axis.

A second table gives the loop's own error xd - x (xd with the p.e.), and `--sensitivity`
how the step's second-half max moves with Gamma (0.8 to 1.2 times each design's): the
max of the step is taken at the start of the half, where the step's slow transient and
the estimates' drift it caused still show, so it moves by a few per cent with Gamma.

    python benchmarks/identify_tracking.py [--set plant.NAME=VALUE ...] [--duration 50]
                                           [--sensitivity]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from controller.analysis.identify_design import design_for
from controller.analysis.identify_fit import identify
from controller.bench.identify_run import run_identification
from controller.bench.metrics import max_abs_error_cmd
from controller.bench.scenario import Scenario, run_scenario
from controller.bench.summary import Metrics
from controller.law.experiments import Window, plan_experiments
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.runtime.overrides import apply_overrides
from plant_emulator.plant.params import PlantParams

TASKS = (("ramp", Tone(0.01, 2.0)), ("sine", Tone(0.01, 2.0)), ("step", Tone(0.02, 5.0)))
AXIS = ["plant.m=2.5", "plant.alpha0=0.6", "plant.alpha1=0.9", "plant.v0=3e-3", "plant.b=1.2"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", dest="items", action="append", default=None)
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--sensitivity", action="store_true")
    a = ap.parse_args()
    axis = apply_overrides({"plant": PlantParams()}, a.items or AXIS)["plant"]
    plan = plan_experiments(Window(force_limit=8.0))
    trace, _, info = run_identification(plan, axis, "cia402")
    r = identify(trace.columns, plan, info.delay, info.encoder)
    designed = design_for(r).controller_params()
    rows = (("thesis design, thesis plant", PlantParams(), ControllerParams()),
            ("thesis defaults, this axis", axis, ControllerParams()),
            ("identified design, this axis", axis, designed))
    print(f"axis: m {axis.m:g} kg, alpha0 {axis.alpha0:g} N, alpha1 {axis.alpha1:g} N, "
          f"v0 {axis.v0 * 1e3:g} mm/s, b {axis.b:g} N s/m; adaptive + thesis p.e., "
          f"{a.duration:g} s, second half, cm; designed gamma {designed.gamma:.4g}")
    own: list[str] = []
    print("| loop | " + " | ".join(f"{t} max | {t} rms" for t, _ in TASKS) + " |")
    print("|---|" + "---|---|" * len(TASKS))
    for label, plant, params in rows:
        cells, own_cells = [], []
        for task, tone in TASKS:
            m, track = run(task, tone, plant, params, a.duration)
            cells += [f"{100 * m.max_abs_error_m:.3f}", f"{100 * m.rms_error_m:.3f}"]
            own_cells += [f"{100 * track:.3f}", f"{100 * m.rms_error_cmd_m:.3f}"]
        print(f"| {label} | " + " | ".join(cells) + " |")
        own.append(f"| {label} | " + " | ".join(own_cells) + " |")
    print("\nthe loop's own error xd - x (xd with the p.e.), second half, cm:")
    print("| loop | " + " | ".join(f"{t} max | {t} rms" for t, _ in TASKS) + " |")
    print("|---|" + "---|---|" * len(TASKS))
    print("\n".join(own))
    if a.sensitivity:
        print("\nstep, second-half max | rms (cm) with Gamma scaled:")
        for label, plant, params in rows[::2]:
            out = []
            for f in (0.8, 0.9, 1.0, 1.1, 1.2):
                p = dataclasses.replace(params, gamma=f * params.gamma)
                m, _ = run("step", TASKS[2][1], plant, p, a.duration)
                out.append(f"{f:g}: {100 * m.max_abs_error_m:.3f} | {100 * m.rms_error_m:.3f}")
            print(f"{label} (gamma {params.gamma:.4g}): " + ", ".join(out))
    return 0


def run(task: str, tone: Tone, plant: PlantParams, params: ControllerParams,
        duration: float) -> tuple[Metrics, float]:
    """The scenario's metrics and its second half's max |xd - x|."""
    s = Scenario(task, "adaptive", duration=duration, pe=(tone,), plant=plant,
                 params=params)
    trace, summary = run_scenario(s)
    return summary.metrics, max_abs_error_cmd(trace)


if __name__ == "__main__":
    sys.exit(main())
