"""Time per control step: float reference, fixed-point Python model, C step (ctypes, C loop).

    python benchmarks/bench_step.py [--vectors firmware_ref/vectors/step_pe.csv]
                                    [--steps 30000] [--c-steps 3000000] [--build-dir DIR]

All four run the same recorded closed-loop inputs (a golden vector file). The C step is
built with the firmware Makefile (-O2) and timed twice: through ctypes (per-call overhead
included) and in a C loop (`replay --bench`). Target: C step < 1 us.
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import tempfile
import time
from pathlib import Path

from controller.fixed.c_step import FIRMWARE_DIR, CInput, COutput, CState, CStep, build
from controller.fixed.qformat import FX
from controller.fixed.step import fc_step
from controller.fixed.vectors import parse_vectors
from controller.law.adaptive import AdaptiveCompensator
from controller.law.base import RefSample

TARGET_NS = 1000.0


def _best_of(fn: object, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vectors", type=Path, default=FIRMWARE_DIR / "vectors" / "step_pe.csv")
    ap.add_argument("--steps", type=int, default=30000, help="Python steps per timing")
    ap.add_argument("--c-steps", type=int, default=3_000_000, help="steps of the C loop")
    ap.add_argument("--build-dir", type=Path, default=None,
                    help="where to build firmware_ref (default: a temporary directory)")
    args = ap.parse_args()

    vec = parse_vectors(args.vectors.read_text())
    inputs = [vec.inputs[i % len(vec.inputs)] for i in range(args.steps)]
    n = len(inputs)
    floats = [(FX.to_float(i.x), FX.to_float(i.v),
               RefSample(FX.to_float(i.xd), FX.to_float(i.vd), FX.to_float(i.ad)))
              for i in inputs]

    def run_float() -> None:
        c = AdaptiveCompensator()
        for x, v, ref in floats:
            c.step(x, v, ref)

    def run_fixed() -> None:
        st = vec.state
        p = vec.params
        for inp in inputs:
            st, _ = fc_step(p, st, inp)

    with tempfile.TemporaryDirectory() as tmp:
        out = build(args.build_dir or Path(tmp), targets=("so", "replay"))
        cs = CStep(out / "libfc.so")
        cp, c_state = cs.params(vec.params), CState()
        cs.lib.fc_init(ctypes.byref(cp), ctypes.byref(c_state))
        cstate = ctypes.byref(c_state)
        c_inputs = [CInput(i.x, i.v, i.xd, i.vd, i.ad) for i in inputs]
        c_out = COutput()
        fc = cs.lib.fc_step
        pp, po = ctypes.byref(cp), ctypes.byref(c_out)

        def run_ctypes() -> None:
            for ci in c_inputs:
                fc(pp, cstate, ctypes.byref(ci), po)

        t_float = _best_of(run_float) / n
        t_fixed = _best_of(run_fixed) / n
        t_ctypes = _best_of(run_ctypes) / n
        res = subprocess.run([str(out / "replay"), "--bench", str(args.c_steps),
                              str(args.vectors)], capture_output=True, text=True, check=True)
        fields = dict(kv.split("=") for kv in res.stdout.split())
        t_c = int(fields["ps_per_step"]) * 1e-12

    rows = [("float reference (Python)", t_float), ("fixed-point model (Python)", t_fixed),
            ("C step via ctypes", t_ctypes), ("C step in a C loop (-O2)", t_c)]
    print(f"{args.vectors.name}: {n} Python steps, {args.c_steps} C steps")
    print(f"{'implementation':30s} {'per step':>12s} {'vs float':>10s} {'vs C loop':>10s}")
    for name, t in rows:
        print(f"{name:30s} {t * 1e9:9.1f} ns {t / t_float:9.2f}x {t / t_c:9.0f}x")
    verdict = "meets" if t_c * 1e9 < TARGET_NS else "MISSES"
    print(f"C step {t_c * 1e9:.1f} ns: {verdict} the < {TARGET_NS:.0f} ns target")


if __name__ == "__main__":
    main()
