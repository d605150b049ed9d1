"""Sweep throughput: scenario-steps per second one by one, batched at N = 64 ... 4096, per
core, against the plant's arithmetic limit, and what a chunk costs on Dask; one run.

    python benchmarks/bench_sweep.py [--duration 10] [--sizes 64,256,1024,4096]
        [--task sine] [--workers N] [--no-dask | --scheduler tcp://HOST:PORT]

The scenarios: the adaptive compensator over gamma x p.e. amplitude (the README's sweep),
each with its own Stribeck velocity (v0 within +-5 %), tiled to N. One by one is
`run_scenario` (the Python loop); batched is `run_batched_loop` in this process (one
core); "all cores" runs chunks of N on `--workers` processes. The arithmetic limit:
flops per ROS3P step (counted from ros3p.h) times the internal steps per period measured
here, at the flop rate of a one-thread numpy DGEMM on this machine (its peak: vector
FMA), so "x % of the limit" says how much of the core the batch turns into plant
arithmetic. Target: batched at N = 1024 >= 30x one by one per core.
"""

from __future__ import annotations

import os

# one BLAS thread: the flop rate below is per core (set before numpy is first imported)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import pickle  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from controller.analysis.sweep import sweep_grid  # noqa: E402
from controller.bench.batch import run_batch  # noqa: E402
from controller.bench.batched_loop import BatchResult, run_batched_loop  # noqa: E402
from controller.bench.chunks import plan_chunks, run_chunk  # noqa: E402
from controller.bench.extras import MissingExtra, require  # noqa: E402
from controller.bench.scenario import Scenario, run_scenario  # noqa: E402

GAMMAS, AMPS = [1.0, 10.0, 100.0], [0.0, 0.005, 0.01, 0.02]
#: Flops of one ROS3P step (ros3p.h): two right-hand sides (27 each: the Stribeck shape,
#: phi and its slope, the friction force), the Jacobian and G = I/(h gamma) - J (15),
#: three closed-form solves (14 each), the stage sums (8 + 2 + 9 + 20) and the solution
#: with its error estimate and norm (24 + 20 + 12 + 4 + 4); the two exp calls (and
#: alpha1(t)'s cos) and the step-size pow come on top and are not counted.
FLOPS_PER_STEP = 2 * 27 + 15 + 3 * 14 + 8 + 2 + 9 + 20 + 24 + 20 + 12 + 4 + 4


def scenarios(task: str, duration: float, n: int) -> list[Scenario]:
    base = Scenario(task=task, controller="adaptive", duration=duration)
    grid = sweep_grid(base, GAMMAS, AMPS, 2.0)
    out = []
    for j in range(n):
        s = grid[j % len(grid)]
        v0 = s.plant.v0 * (1.0 + 0.1 * ((j * 0.6180339887) % 1.0 - 0.5))
        out.append(dataclasses.replace(s, plant=s.plant.with_(v0=v0)))
    return out


def dgemm_flops(size: int = 512, repeat: int = 5) -> float:
    """Flop rate of a one-thread numpy matrix product (best of `repeat`)."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((size, size)), rng.standard_normal((size, size))
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeat))
    return 2.0 * size ** 3 / best


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def steps_per_period(results: list[BatchResult], n_steps: int) -> tuple[float, float]:
    acc = sum(r.internal_steps for r in results) / (len(results) * n_steps)
    rej = sum(r.rejected_steps for r in results) / (len(results) * n_steps)
    return acc, rej


def dask_costs(items: list[Scenario], scheduler: str | None, workers: int) -> None:
    """Per chunk on Dask: task round trip, serialisation of a chunk's input and results,
    and a chunk computed on the cluster against the same chunk here."""
    from distributed import Client, LocalCluster

    cluster = None
    t0 = time.perf_counter()
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                               dashboard_address=None)
        scheduler = cluster.scheduler_address
    client = Client(scheduler, set_as_default=False)
    client.wait_for_workers(1)
    start_s = time.perf_counter() - t0
    try:
        where = f"LocalCluster of {workers} worker processes" if cluster else scheduler
        print(f"dask ({where}; cluster and client up in {start_s:.2f} s):")
        client.submit(int, 0, pure=False).result()
        trips = []
        for i in range(20):
            t0 = time.perf_counter()
            client.submit(int, i, pure=False).result()
            trips.append(time.perf_counter() - t0)
        print(f"  task round trip (submit -> result, no work): median "
              f"{1e3 * statistics.median(trips):.2f} ms, max {1e3 * max(trips):.2f} ms")
        chunk = plan_chunks(items, len(items))[0]
        t0 = time.perf_counter()
        blob = pickle.dumps(chunk.scenarios, protocol=pickle.HIGHEST_PROTOCOL)
        t_in = time.perf_counter() - t0
        t0 = time.perf_counter()
        local = run_chunk(chunk.scenarios, True)
        t_run = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = pickle.dumps(local, protocol=pickle.HIGHEST_PROTOCOL)
        t_out = time.perf_counter() - t0
        print(f"  a chunk of {len(items)} scenarios: input {len(blob) / 1e6:.2f} MB "
              f"pickled in {1e3 * t_in:.1f} ms, results {len(out) / 1e6:.2f} MB in "
              f"{1e3 * t_out:.1f} ms ({len(blob) / len(items):.0f} + "
              f"{len(out) / len(items):.0f} bytes a scenario)")
        t0 = time.perf_counter()
        remote = client.submit(run_chunk, chunk.scenarios, True, pure=False).result()
        t_remote = time.perf_counter() - t0
        same = all(a.summary == dataclasses.replace(b.summary,
                                                    wall_time_s=a.summary.wall_time_s)
                   for a, b in zip(local, remote, strict=True))
        print(f"  the chunk computed here {t_run:.3f} s, on the cluster {t_remote:.3f} s: "
              f"{1e3 * (t_remote - t_run):+.1f} ms per chunk for transport and start-up "
              f"({100 * (t_remote - t_run) / t_run:+.1f} %); identical results: {same}")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s a scenario")
    ap.add_argument("--sizes", default="64,256,1024,4096", help="batch sizes N")
    ap.add_argument("--task", default="sine")
    ap.add_argument("--one-by-one", type=int, default=12, metavar="K",
                    help="scenarios timed one by one (default 12, the grid)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask costs")
    ap.add_argument("--scheduler", help="measure the Dask costs on this cluster instead "
                                        "of a LocalCluster")
    args = ap.parse_args()
    if not args.no_dask:
        try:
            require("cluster")
        except MissingExtra as exc:
            ap.error(f"measuring the Dask costs {exc}; or --no-dask")
    sizes = [int(s) for s in args.sizes.split(",")]
    n_steps = round(args.duration * 1000)
    print(f"sweep throughput: adaptive, task {args.task}, gamma x p.e. grid, v0 +-5 %, "
          f"{args.duration:g} s at 1 kHz per scenario; {os.cpu_count()} cores")
    flops = dgemm_flops()

    one = scenarios(args.task, args.duration, args.one_by_one)
    t0 = time.perf_counter()
    alone = [run_scenario(s)[1] for s in one]
    t_one = time.perf_counter() - t0
    rate_one = len(one) * n_steps / t_one

    rows = []
    for n in sizes:
        items = scenarios(args.task, args.duration, n)
        t0 = time.perf_counter()
        res, _ = run_batched_loop(items)
        t = time.perf_counter() - t0
        rows.append((n, n * n_steps / t, *steps_per_period(res, n_steps)))
        if n == sizes[0]:
            same = all(r.summary.metrics == a.metrics for r, a in zip(res, alone, strict=False))
    n_all = 1024 * args.workers
    items = scenarios(args.task, args.duration, n_all)
    t0 = time.perf_counter()
    run_batch(items, workers=args.workers, chunk_size=1024)
    t_all = time.perf_counter() - t0
    rate_all = n_all * n_steps / t_all

    print(f"{'':30} {'scen-steps/s':>13} {'vs 1 by 1':>10} {'per core':>9} "
          f"{'ns/scen-step':>13} {'ROS3P steps/period':>19}")
    print(f"{'one by one (1 core)':30} {rate_one:13.4g} {1.0:9.1f}x {1.0:8.1f}x "
          f"{1e9 / rate_one:13.0f}")
    for n, rate, acc, rej in rows:
        print(f"{'batched N=' + str(n) + ' (1 core)':30} {rate:13.4g} {rate / rate_one:9.1f}x "
              f"{rate / rate_one:8.1f}x {1e9 / rate:13.0f} {acc:11.2f} +{rej:.2f} rej")
    label = f"batched {args.workers} x N=1024"
    print(f"{label + ' (' + str(args.workers) + ' cores)':30} {rate_all:13.4g} "
          f"{rate_all / rate_one:9.1f}x {rate_all / rate_one / args.workers:8.1f}x "
          f"{1e9 / rate_all:13.0f}")
    print(f"  batched figures equal one by one (N={sizes[0]}, first {len(alone)}): {same}")
    at = next((r for r in rows if r[0] == 1024), rows[-1])
    per_period = FLOPS_PER_STEP * (at[2] + at[3])
    limit = flops / per_period
    print(f"arithmetic limit: {FLOPS_PER_STEP} flops per ROS3P step x {at[2] + at[3]:.2f} "
          f"steps per period (accepted + rejected, N={at[0]}) = {per_period:.0f} flops per "
          f"scenario-step; one-thread DGEMM here {flops / 1e9:.1f} GFLOP/s -> "
          f"{limit:.3g} scenario-steps/s per core")
    print(f"  batched N={at[0]} runs at {at[1]:.3g} /s: {100 * at[1] / limit:.1f} % of that "
          f"limit ({limit / at[1]:.0f}x below it; target >= 30x one by one per core: "
          f"{at[1] / rate_one:.1f}x)")
    if not args.no_dask:
        dask_costs(scenarios(args.task, args.duration, 1024), args.scheduler, args.workers)


if __name__ == "__main__":
    main()
