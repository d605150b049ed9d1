"""Chunks of a batch on an existing Dask cluster (dask.distributed), for studies larger
than one machine.

`Cluster.connect("tcp://HOST:PORT")` reaches the scheduler (a clear `ClusterError` if it
cannot, or if its workers run another friction-hil), and `run_chunks` submits one task a
chunk (`controller.bench.chunks.run_chunk`: the scenarios go pickled, the results come
back; no trace travels). Every worker needs this package installed, same version. Dask
(the ``[cluster]`` extra) is imported here only, when a cluster is asked for, so no other
command pays for it or needs it.
"""

from __future__ import annotations

import sys
import uuid
from collections.abc import Sequence
from typing import Any

from controller.bench.batched_loop import BatchResult
from controller.bench.chunks import Chunk, Progress, run_chunk
from controller.bench.extras import require


class ClusterError(RuntimeError):
    """The scheduler cannot be reached or its workers cannot run this package's chunks."""


def package_version() -> str:
    """friction-hil's version and the Python it runs on, as a worker reports it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("friction-hil")
    except PackageNotFoundError:
        v = "not installed"
    return f"friction-hil {v}, Python {sys.version_info[0]}.{sys.version_info[1]}"


class Cluster:
    """A connection to a Dask scheduler that runs chunks of scenarios."""

    def __init__(self, client: Any) -> None:
        self.client = client

    @classmethod
    def connect(cls, address: str, timeout: float = 10.0) -> Cluster:
        """Connect to the scheduler at `address` (tcp://HOST:PORT); checks that it has
        workers and that they run this friction-hil. Raises ClusterError, or MissingExtra
        without dask.distributed (the ``[cluster]`` extra)."""
        if not address.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise ClusterError(f"scheduler address {address!r} is not tcp://HOST:PORT")
        require("cluster")
        from distributed import Client

        try:
            client = Client(address, timeout=f"{timeout}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {address}: "
                               f"{exc.__class__.__name__}: {exc}") from None
        cluster = cls(client)
        try:
            cluster.check_workers(timeout)
        except ClusterError:
            client.close()
            raise
        return cluster

    def check_workers(self, timeout: float) -> None:
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ClusterError(f"the Dask scheduler has no workers after {timeout:g} s "
                               "(start some: dask worker tcp://HOST:PORT)") from None
        here = package_version()
        theirs = self.client.run(package_version)
        other = {w: v for w, v in theirs.items() if v != here}
        if other:
            w, v = next(iter(other.items()))
            raise ClusterError(f"{len(other)} Dask worker(s) run {v} (e.g. {w}), this "
                               f"client {here}: install the same friction-hil on every "
                               "worker")

    @property
    def n_workers(self) -> int:
        """Worker threads of the cluster (the number of chunks it runs at once)."""
        return max(1, sum(self.client.nthreads().values()))

    def run_chunks(self, chunks: Sequence[Chunk], progress: Progress
                   ) -> list[list[BatchResult]]:
        """Each chunk's results, in order; progress counts finished chunks."""
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures = [self.client.submit(run_chunk, c.scenarios, c.batched, pure=False,
                                      key=f"friction-hil-chunk-{token}-{i}")
                   for i, c in enumerate(chunks)]
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[list[BatchResult] | None] = [None] * len(chunks)
        try:
            with self.client.as_current():  # as_completed finds its client there
                for fut in as_completed(futures):
                    i = index[fut.key]
                    results[i] = fut.result()
                    progress.chunk(i, 1.0)
                    progress.report()
        finally:
            for f in futures:
                f.release()
        return [r for r in results if r is not None]

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
