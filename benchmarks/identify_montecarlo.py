"""A Monte-Carlo study of the identification errors over drawn true axes, with
the same experiment code offline through the wire model of each profile, on the batched
loop (`controller.bench.identify_batch`).

    python benchmarks/identify_montecarlo.py [--samples 40] [--seed 1] [--workers 2]
        [--batch 16] [--profiles cia402,friction-hil]

Draws (one numpy Generator seeded by --seed, all samples up front): m lognormal(median
3 kg, sigma 0.6), alpha0 uniform(0.3, 2) N, alpha1 uniform(0.2, 1.5) N, v0 lognormal
(median 2 mm/s, 0.4), b uniform(0.2, 5) N s/m, sigma0 lognormal(median 1e5 N/m, 0.4),
sigma1 = sqrt(sigma0). Force limit 8 N, the default window. Prints the percentiles of
the relative error of each parameter (p50, p95, max of |error|), how many samples missed
the tolerance (m, alpha0, b 5 %; alpha1, v0 10 %; sigma0 30 %), and the `friction-hil
identify` command that reproduces the worst sample of each parameter. The samples run in
batches of --batch axes (one program per axis, the plants and the wire model batched:
each axis' record is bit for bit its one-by-one run), the batches in a pool of --workers
processes, each fitting its own axes; the wall time and the one-by-one time of the first
batch, measured in the same run, are printed.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

NAMES = ("m", "alpha0", "alpha1", "v0", "b", "sigma0")
TOLERANCE = {"m": 0.05, "alpha0": 0.05, "b": 0.05, "alpha1": 0.10, "v0": 0.10,
             "sigma0": 0.30}
DRAWN = ("m", "alpha0", "alpha1", "v0", "b", "sigma0", "sigma1")


def draw(n: int, seed: int) -> list[dict[str, float]]:
    g = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s0 = float(1e5 * math.exp(0.4 * g.standard_normal()))
        out.append({"m": float(3.0 * math.exp(0.6 * g.standard_normal())),
                    "alpha0": float(g.uniform(0.3, 2.0)), "alpha1": float(g.uniform(0.2, 1.5)),
                    "v0": float(2e-3 * math.exp(0.4 * g.standard_normal())),
                    "b": float(g.uniform(0.2, 5.0)), "sigma0": s0, "sigma1": math.sqrt(s0)})
    return out


def command(profile: str, p: dict[str, float]) -> str:
    sets = " ".join(f"--set plant.{k}={p[k]!r}" for k in DRAWN)
    return f"friction-hil identify --drive {profile} --force-limit 8 {sets} --out out/mc-worst"


def _errors(p: dict[str, float], r) -> dict[str, float]:  # type: ignore[no-untyped-def]
    st = r.stribeck
    got = {"m": r.mass, "alpha0": st and st.alpha0, "alpha1": st and st.alpha1,
           "v0": st and st.v0, "b": st and st.b, "sigma0": r.sigma0}
    return {k: (got[k].value / p[k] - 1.0) if got[k] is not None else math.nan for k in NAMES}


def batch(job: tuple[str, list[dict[str, float]]]) -> list[dict[str, float]]:
    """Identify the axes of one batch (run together, fitted one by one)."""
    from controller.analysis.identify_fit import identify
    from controller.bench.identify_batch import run_identification_batch
    from controller.law.experiments import Window, plan_experiments
    from plant_emulator.plant.params import PlantParams

    profile, axes = job
    plan = plan_experiments(Window(force_limit=8.0))
    traces, _, info = run_identification_batch(plan, [PlantParams(**p) for p in axes],
                                               profile)
    return [_errors(p, identify(tr.columns, plan, info.delay, info.encoder))
            for p, tr in zip(axes, traces, strict=True)]


def one_by_one(job: tuple[str, list[dict[str, float]]]) -> list[dict[str, float]]:
    """The same axes one after the other (`run_identification`): the baseline."""
    from controller.analysis.identify_fit import identify
    from controller.bench.identify_run import run_identification
    from controller.law.experiments import Window, plan_experiments
    from plant_emulator.plant.params import PlantParams

    profile, axes = job
    plan = plan_experiments(Window(force_limit=8.0))
    out = []
    for p in axes:
        trace, _, info = run_identification(plan, PlantParams(**p), profile)
        out.append(_errors(p, identify(trace.columns, plan, info.delay, info.encoder)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=16, help="axes per batch")
    ap.add_argument("--profiles", default="cia402,friction-hil")
    a = ap.parse_args()
    if a.samples < 1 or a.batch < 1 or a.workers < 1:
        ap.error("--samples, --batch and --workers must be >= 1")
    samples = draw(a.samples, a.seed)
    for profile in a.profiles.split(","):
        jobs = [(profile, samples[i:i + a.batch]) for i in range(0, a.samples, a.batch)]
        t0 = time.perf_counter()
        with ProcessPoolExecutor(a.workers) as pool:
            errs = [e for chunk in pool.map(batch, jobs) for e in chunk]
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        again = one_by_one(jobs[0])
        alone = time.perf_counter() - t0
        t0 = time.perf_counter()
        batch(jobs[0])
        batched = time.perf_counter() - t0
        same = all(x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k]))
                   for x, y in zip(again, errs, strict=False) for k in NAMES)
        print(f"{profile}: {a.samples} samples in {wall:.1f} s ({len(jobs)} batches of up "
              f"to {a.batch}, {a.workers} workers); the first batch of {len(jobs[0][1])} "
              f"in one process: batched {batched:.1f} s, one by one {alone:.1f} s "
              f"({alone / batched:.2f}x, fits included); its errors equal one by one: {same}")
        print(f"{profile}: {a.samples} samples, seed {a.seed}; |relative error| in %")
        print("| parameter | p50 | p95 | max | missed tolerance | not identified |")
        print("|---|---|---|---|---|---|")
        worst = {}
        for k in NAMES:
            e = np.array([abs(x[k]) for x in errs])
            ok = np.isfinite(e)
            if not ok.any():
                print(f"| {k} | - | - | - | - | {int((~ok).sum())} |")
                continue
            missed = int(np.sum(e[ok] > TOLERANCE[k]))
            i = int(np.nanargmax(e))
            worst[k] = (e[i], i)
            print(f"| {k} | {100 * np.percentile(e[ok], 50):.3g} | "
                  f"{100 * np.percentile(e[ok], 95):.3g} | {100 * e[ok].max():.3g} | "
                  f"{missed} (tolerance {100 * TOLERANCE[k]:g} %) | {int((~ok).sum())} |")
        for k, (e, i) in worst.items():
            print(f"worst {k} ({100 * e:.3g} %), sample {i}: {command(profile, samples[i])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
