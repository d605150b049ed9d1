"""``python tests/hil/overrun_node.py TICK:US run ARGS...``: the controller node
(``python -m controller run ARGS...``) with an injected compute overrun: the law's step
of tick TICK busy-waits US microseconds first, inside what the node times as its compute.
The real-time HIL test's negative control (`test_hil_realtime.py`); a script, not a
module of the product, started by the harness in place of the controller node
(`with_overrun`)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

SCRIPT = Path(__file__).resolve()


def parse_overrun(text: str) -> tuple[int, int]:
    """``TICK:US`` -> (tick, microseconds): tick >= 0, microseconds > 0."""
    try:
        tick, us = (int(part) for part in text.split(":"))
    except ValueError:
        raise ValueError(f"overrun {text!r}: expected TICK:US (integers)") from None
    if tick < 0 or us <= 0:
        raise ValueError(f"overrun {text!r}: TICK must be >= 0 and US > 0")
    return tick, us


def busy_wait(ns: int) -> None:
    """Spin on the CPU for `ns` (it keeps the CPU busy, as a slow step would)."""
    end = time.perf_counter_ns() + ns
    while time.perf_counter_ns() < end:
        pass


@contextmanager
def with_overrun(tick: int, us: int) -> Iterator[None]:
    """The harness (`controller.bench.hil`) starts this script as its controller node."""
    import pytest

    import controller.bench.hil as hil

    original: Callable[..., list[str]] = hil.controller_args

    def controller_args(*args: object, **kw: object) -> list[str]:
        argv = original(*args, **kw)
        assert argv[:2] == ["-m", "controller"], argv
        return [str(SCRIPT), f"{tick}:{us}", *argv[2:]]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(hil, "controller_args", controller_args)
        yield


def main(argv: list[str]) -> int:
    from controller.cli import nodes
    from controller.node import ControlLaw

    tick, us = parse_overrun(argv[0])
    step = ControlLaw.step

    def slow_step(self: ControlLaw, k: int, x: float, v: float
                  ) -> tuple[float, float, float, float]:
        if k == tick:
            busy_wait(1000 * us)
        return step(self, k, x, v)

    ControlLaw.step = slow_step  # type: ignore[method-assign]
    return nodes.main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
