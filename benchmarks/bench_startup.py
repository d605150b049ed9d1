"""Start-up time of the command lines against a bare interpreter measured in the same run.

    python benchmarks/bench_startup.py [--runs 5]

Each command is started ``--runs`` times as a fresh process (``python -m ... --help``:
parse, print, exit) and its median wall time printed with the ratio to ``python -c pass``
(the interpreter's own start-up, the floor). ``friction-hil --help`` imports no
subcommand module; ``friction-hil CMD --help`` imports CMD's only; ``python -m controller
run --help`` is the controller node's (no plant, scipy or matplotlib).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

COMMANDS = (
    ("python -c pass", ["-c", "pass"]),
    ("friction-hil --help", ["-m", "controller.cli.main", "--help"]),
    *((f"friction-hil {c} --help", ["-m", "controller.cli.main", c, "--help"])
      for c in ("simulate", "compare", "reproduce", "sweep", "montecarlo", "pe", "hil")),
    ("python -m controller run --help", ["-m", "controller", "run", "--help"]),
    ("python -m controller log --help", ["-m", "controller", "log", "--help"]),
)


def wall(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="starts per command (default 5)")
    runs = ap.parse_args().runs
    times = {}
    for _ in range(runs):  # interleaved, so a busy spell of the machine hits them all
        for name, args in COMMANDS:
            times.setdefault(name, []).append(wall(args))
    base = statistics.median(times["python -c pass"])
    print(f"start-up, median of {runs} starts (this machine, {sys.executable})")
    print(f"{'command':<36} {'s':>7} {'x pass':>7}")
    for name, _ in COMMANDS:
        t = statistics.median(times[name])
        print(f"{name:<36} {t:7.3f} {t / base:7.1f}")


if __name__ == "__main__":
    main()
