"""``python -m controller sentinel``: one platform-stall sentinel
(`controller.bench.stall_sentinel`); standard library only, so it starts fast."""

from __future__ import annotations

import argparse
from pathlib import Path

from controller.bench.stall_sentinel import PRIORITY, SentinelConfig, run_sentinel
from controller.cli.errors import CliError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sentinel", help="platform-stall sentinel (SCHED_FIFO, one CPU)")
    p.add_argument("--period-us", type=float, default=1000.0)
    p.add_argument("--threshold-us", type=float, default=500.0)
    p.add_argument("--cpu", type=int, default=None, help="pin to this CPU")
    p.add_argument("--rt-priority", type=int, default=PRIORITY,
                   help="SCHED_FIFO priority (0: normal scheduling)")
    p.add_argument("--out", type=Path, required=True, help="gaps (CSV: due_ns, wake_ns)")
    p.add_argument("--summary", type=Path, default=None, help="JSON summary")
    p.add_argument("--ready", type=Path, default=None, help="create FILE once running")
    p.set_defaults(func=cmd_sentinel)


def cmd_sentinel(args: argparse.Namespace) -> int:
    try:
        cfg = SentinelConfig(round(args.period_us * 1e3), round(args.threshold_us * 1e3))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    run_sentinel(cfg, args.cpu, args.rt_priority, args.out, args.summary, args.ready)
    return 0
