"""scipy Radau references of the PID loop on each baseline task, stored with the tests.

    python tests/plant_emulator/plant/radau_reference.py      # recompute and write them all

The closed loop on `plant_emulator.plant.radau.RadauPlant` (solve_ivp Radau, rtol 1e-9, one
integration per 1 ms control period, force held) costs about 4 s of CPU per simulated
second: the eight cases of test_stepper_accuracy.py took 12 minutes of a CI worker, more
than the rest of the host suite. So the full runs are computed here, once, and stored
every STRIDE-th tick (x and v, float64); each file carries the key of everything the run
depends on (plant parameters, gains, task, duration, the solver's settings), and the
tests check both ends: the compiled stepper, run live, against the stored reference over
the whole run, and a live Radau run of the first PREFIX_S seconds against the stored
prefix (so the files stay scipy's, not a number somebody typed).
"""

from __future__ import annotations

import hashlib
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

from controller.bench.closed_loop import run_closed_loop
from controller.law.pid import PID
from controller.law.reference import Reference, task
from plant_emulator.plant.params import variant
from plant_emulator.plant.radau import RadauPlant

DIR = Path(__file__).with_name("radau_reference")
STRIDE = 10  # ticks between stored samples (10 ms at 1 kHz)
PREFIX_S = 1.0  # seconds of each case re-integrated live by the tests

Case = tuple[str, float, str]  # task, duration (s), plant variant

CASES: list[Case] = [
    ("ramp", 50.0, "nominal"), ("sine", 50.0, "nominal"), ("step", 50.0, "nominal"),
    ("ramp", 10.0, "lugre_h"), ("ramp", 10.0, "lorentz_stribeck"),
    ("step", 10.0, "actuator_10hz"), ("ramp", 10.0, "alpha1_varying"),
    ("step", 10.0, "v0_plus10")]


def case_id(case: Case) -> str:
    return f"{case[0]}-{case[2]}-{case[1]:g}s"


def key(case: Case) -> str:
    """What the stored run depends on, hashed: a changed parameter makes it stale."""
    name, duration, plant = case
    solver = RadauPlant()
    text = repr((name, duration, asdict(variant(plant)), asdict(PID().params), PID().dt,
                 repr(task(name)), solver.method, solver.rtol, solver.atol.tolist(),
                 STRIDE))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run(case: Case, radau: bool, duration: float | None = None) -> tuple[np.ndarray, ...]:
    """x, v of the PID loop every STRIDE-th tick: on Radau, or on the compiled stepper."""
    from plant_emulator.plant.stepper import Plant

    name, full, plant_name = case
    params = variant(plant_name)
    plant = RadauPlant(params) if radau else Plant(params)
    trace = run_closed_loop(PID(), plant, Reference(task(name)), duration or full)
    return trace["x"][::STRIDE].copy(), trace["v"][::STRIDE].copy()


def path(case: Case) -> Path:
    return DIR / f"{case_id(case)}.npz"


def load(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """The stored x, v; a missing or stale file names the command that remakes it."""
    p = path(case)
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: run python {Path(__file__).name}")
    with np.load(p) as data:
        if str(data["key"]) != key(case):
            raise ValueError(f"{p} is stale (its key {data['key']} is not {key(case)}): the "
                             f"plant, the gains, the task or the solver changed; run python "
                             f"tests/plant_emulator/plant/{Path(__file__).name}")
        return data["x"], data["v"]


def _write(case: Case) -> str:
    x, v = run(case, radau=True)
    DIR.mkdir(exist_ok=True)
    tmp = path(case).with_suffix(".tmp.npz")
    np.savez_compressed(tmp, x=x, v=v, key=np.array(key(case)))
    tmp.replace(path(case))
    return f"wrote {path(case)} ({len(x)} samples)"


def main() -> int:
    with ProcessPoolExecutor(max_workers=2) as pool:
        for line in pool.map(_write, CASES):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
