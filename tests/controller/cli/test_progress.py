"""The stderr progress bar (controller.cli.progress): counts, rate and time left."""

from __future__ import annotations

import io
import time

from controller.cli.progress import ProgressBar


def test_a_counting_bar_shows_done_of_total_rate_and_time_left() -> None:
    out = io.StringIO()
    bar = ProgressBar(out, "mc ", delay=0.0, min_total=0.0, interval=0.0, total=1000,
                      unit="samples")
    time.sleep(0.05)
    bar(0.25)
    line = out.getvalue().rsplit("\r", 1)[-1]
    assert "250/1000 samples" in line and "/s" in line and "ETA" in line
    bar(1.0)
    assert out.getvalue().endswith("\n") and "1000/1000 samples" in out.getvalue()


def test_a_short_run_stays_quiet() -> None:
    out = io.StringIO()
    bar = ProgressBar(out, "x ", total=10, unit="samples")
    bar(0.5)
    bar(1.0)
    assert out.getvalue() == ""
