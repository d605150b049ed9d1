"""Where a batch of scenarios runs: ``--workers`` processes here, or ``--scheduler`` a
Dask cluster; ``--chunk`` scenarios at most per batched chunk (sweep, montecarlo)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from controller.cli.errors import CliError, require_extra

if TYPE_CHECKING:
    from controller.bench.cluster import Cluster


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="processes on this machine (default: cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask scheduler's workers instead "
                        "(dask scheduler / dask worker, see the README)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="give up reaching the scheduler after this long (default 10)")
    p.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="scenarios per batched chunk, at most (default 1024)")


def check_cluster_arguments(args: argparse.Namespace) -> None:
    """--workers and --chunk: >= 1 when given."""
    for name in ("workers", "chunk"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise CliError(f"--{name} must be >= 1, got {value}")


def cluster_from_args(args: argparse.Namespace) -> Cluster | None:
    """The Dask cluster of --scheduler, connected and checked (None: run here); it needs
    the ``[cluster]`` extra."""
    if not args.scheduler:
        return None
    require_extra("cluster", "--scheduler")
    from controller.bench.cluster import Cluster, ClusterError

    try:
        return Cluster.connect(args.scheduler, timeout=args.connect_timeout)
    except ClusterError as exc:
        raise CliError(f"--scheduler: {exc}") from None
