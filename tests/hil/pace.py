"""How fast this machine runs Python: the calibration of the HIL suite's guest run.

`seconds()` times a fixed pure-Python workload (integer arithmetic, lists, dicts and
calls: what a node's cycle does) as the best of a few tries. tools/run_hil_tests.sh
measures it on the host and hands it to the vcan0 guest (``FRICTION_HIL_HOST_PACE_S``),
whose conftest measures it again: their ratio is how much slower the guest runs Python.
``python tests/hil/pace.py`` prints the host's figure.
"""

from __future__ import annotations

import time

WORK = 30_000


def _workload(n: int) -> int:
    acc, table = 0, {}
    for i in range(n):
        key = i & 255
        table[key] = table.get(key, 0) + i
        acc = (acc * 31 + len(str(i)) + sum([i, key, acc & 7])) & 0xFFFF_FFFF
    return acc


def seconds(tries: int = 3) -> float:
    """Best wall time of `tries` runs of the workload [s]."""
    best = float("inf")
    for _ in range(tries):
        t0 = time.perf_counter()
        _workload(WORK)
        best = min(best, time.perf_counter() - t0)
    return best


if __name__ == "__main__":
    print(f"{seconds():.6f}")
