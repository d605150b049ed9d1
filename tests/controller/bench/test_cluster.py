"""Chunks on a real Dask cluster (controller.bench.cluster): a LocalCluster of two worker
processes on this machine gives the local results, scenario for scenario, bit for bit."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.bench.batch import run_batch
from controller.bench.cluster import Cluster, ClusterError
from controller.bench.scenario import Scenario
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from plant_emulator.plant.params import variant


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                      dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def _scenarios() -> list[Scenario]:
    base = Scenario("step", "adaptive", 0.8, pe=(Tone(0.02, 5.0),),
                    plant=variant("combined_5_3"), variant="combined_5_3")
    out = [dataclasses.replace(base, plant=base.plant.with_(v0=1e-3 * (0.9 + 0.02 * i)),
                               params=ControllerParams(gamma=5.0 + i))
           for i in range(10)]
    out.append(dataclasses.replace(base, arith="fixed"))  # one by one, on a worker too
    return out


def test_a_local_cluster_gives_the_local_results(scheduler: str) -> None:
    items = _scenarios()
    local = run_batch(items, workers=1)
    shares = []
    with Cluster.connect(scheduler) as cluster:
        assert cluster.n_workers == 2
        remote = run_batch(items, cluster=cluster, chunk_size=3, progress=shares.append)
    assert len(remote) == len(local)
    for a, b in zip(local, remote, strict=True):
        assert a.summary.metrics == b.summary.metrics
        assert (a.estimate_drift, a.final_estimates) == (b.estimate_drift, b.final_estimates)
    assert shares[-1] == 1.0 and shares == sorted(shares)


def test_an_unreachable_scheduler_is_one_clear_error() -> None:
    start = time.monotonic()
    with pytest.raises(ClusterError, match="cannot reach the Dask scheduler at tcp://"):
        Cluster.connect("tcp://127.0.0.1:9", timeout=1.0)
    assert time.monotonic() - start < 15.0
    with pytest.raises(ClusterError, match="is not tcp://HOST:PORT"):
        Cluster.connect("127.0.0.1:8786")


def test_a_study_on_the_cluster_is_the_local_study(scheduler: str, tmp_path: Path) -> None:
    """friction-hil montecarlo --scheduler: samples.csv identical to the local run's."""
    from controller.cli.main import main

    study = ["montecarlo", "--task", "step", "--controller", "adaptive", "--pe", "0.02@5",
             "--duration", "1", "--samples", "7", "--seed", "5", "--vary",
             "plant.v0=normal:1e-3:1e-4", "--vary", "controller.kp=uniform:2:4"]
    assert main([*study, "--workers", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*study, "--scheduler", scheduler, "--chunk", "2",
                 "--out", str(tmp_path / "dask")]) == 0
    local = (tmp_path / "local" / "samples.csv").read_text()
    assert (tmp_path / "dask" / "samples.csv").read_text() == local
