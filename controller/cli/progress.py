"""A carriage-return progress bar on stderr for long runs (quiet when not a terminal)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import TextIO


class ProgressBar:
    """Carriage-return progress bar for `run_closed_loop(progress=...)`.

    Short runs stay quiet: drawing starts once `delay` seconds have passed and the run is
    projected to take at least `min_total` seconds (or has already). Redraws at most every
    `interval` seconds and ends the line on completion if anything was drawn.
    """

    def __init__(self, stream: TextIO, label: str = "", delay: float = 0.5,
                 min_total: float = 2.0, width: int = 30, interval: float = 0.1,
                 total: int | None = None, unit: str = "") -> None:
        self.stream, self.label, self.width = stream, label, width
        self.total, self.unit = total, unit  # counts: "312/1000 samples  41.2/s"
        self.delay, self.min_total, self.interval = delay, min_total, interval
        self.start = time.monotonic()
        self.last = -math.inf
        self.drawn = False

    def _worth_showing(self, frac: float, elapsed: float) -> bool:
        if elapsed < self.delay:
            return False
        if frac >= 1.0:  # nothing drawn yet: the final line, if the run was long enough
            return elapsed >= self.min_total
        projected = elapsed / frac if frac > 0 else math.inf
        return max(projected, elapsed) >= self.min_total

    def __call__(self, frac: float) -> None:
        now = time.monotonic()
        elapsed = now - self.start
        if not self.drawn and not self._worth_showing(frac, elapsed):
            return
        if frac < 1.0 and now - self.last < self.interval:
            return
        self.last = now
        frac = min(max(frac, 0.0), 1.0)
        filled = round(self.width * frac)
        bar = "#" * filled + "." * (self.width - filled)
        eta = f"ETA {elapsed * (1 - frac) / frac:5.1f} s" if frac > 0 else "ETA   ?"
        if frac >= 1.0:
            eta = f"done in {elapsed:.1f} s"
        count = ""
        if self.total is not None:
            done = frac * self.total
            rate = done / elapsed if elapsed > 0 else 0.0
            count = f" {done:.0f}/{self.total} {self.unit} {rate:.3g}/s "
        self.stream.write(f"\r{self.label}[{bar}] {100 * frac:3.0f}%{count} {eta}  ")
        self.drawn = True
        if frac >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


def progress_for(args: argparse.Namespace, label: str, total: int | None = None,
                 unit: str = "") -> ProgressBar | None:
    """Bar per ``--progress`` / ``--no-progress``; by default on a TTY, for runs > ~2 s.
    With `total`, it also counts (`unit` done of `total`, rate per second)."""
    if args.progress is False or (args.progress is None and not sys.stderr.isatty()):
        return None
    if args.progress:
        return ProgressBar(sys.stderr, label, delay=0.0, min_total=0.0, total=total,
                           unit=unit)
    return ProgressBar(sys.stderr, label, total=total, unit=unit)


def add_progress_argument(p: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress`` (default: on a terminal, for runs over ~2 s)."""
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="force / suppress the stderr progress bar (default: on a terminal, "
                        "for runs longer than 2 s)")
