"""How fast this machine runs Python: the calibration of the HIL suite's guest run.

`seconds()` times a fixed pure-Python workload (integer arithmetic, lists, dicts and
calls: what a node's cycle does). tools/run_hil_tests.sh measures its best of a few
tries on the host and hands it to the vcan0 guest (``FRICTION_HIL_HOST_PACE_S``), whose
conftest measures the mean of a few tries (the vCPU stalls count): their ratio is how
much slower the guest runs Python than the host can.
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


def seconds(tries: int = 3, best: bool = True) -> float:
    """Wall time of the workload [s]: the best of `tries` runs (the machine's speed), or
    their mean (`best=False`: its speed with the stalls it had meanwhile)."""
    times = []
    for _ in range(tries):
        t0 = time.perf_counter()
        _workload(WORK)
        times.append(time.perf_counter() - t0)
    return min(times) if best else sum(times) / len(times)


if __name__ == "__main__":
    print(f"{seconds():.6f}")
