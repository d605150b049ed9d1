"""Float reference vs fixed-point step (controller.analysis.compare): tracking within
5 % / 0.2 mm on the baseline tasks with p.e., the per-step force difference inside its
derived budget, the word-length sweep and the C step in the comparison."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from controller.analysis.compare import run_compare, word_length_sweep
from controller.cli.compare import format_compare
from controller.fixed.c_step import build
from controller.law.reference import Tone

BASELINE = {"ramp": (Tone(0.01, 2.0),), "sine": (Tone(0.01, 2.0),), "step": (Tone(0.02, 5.0),)}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@cache
def compared(task: str) -> dict:
    return run_compare(task, BASELINE[task], 50.0)


@pytest.mark.parametrize("task", list(BASELINE))
def test_fixed_tracks_like_float(task: str) -> None:
    """50 s with the thesis' p.e.: RMS tracking error within 5 % (or 0.2 mm) of the float."""
    tr = compared(task)["tracking"]
    print(format_compare(compared(task)))
    assert abs(tr["rms_error_fixed_m"] - tr["rms_error_float_m"]) <= max(
        0.05 * tr["rms_error_float_m"], 2e-4)
    assert tr["within_tolerance"]


@pytest.mark.parametrize("task", list(BASELINE))
def test_force_difference_inside_the_derived_budget(task: str) -> None:
    """Same inputs, every step: |u_fixed - u_float| <= budget from the format table, and
    the estimates stay inside theirs; the budget is tens to hundreds of LSB, not a fit."""
    sh = compared(task)["shadow"]
    assert sh["force_within_budget"] and sh["theta_within_budget"]
    assert sh["force_worst_ratio"] <= 1.0
    assert 0.5 <= sh["force_budget_max_lsb"] <= 1000
    assert sh["force_diff"]["max_lsb"] < sh["force_budget_max_lsb"]


def test_word_length_sweep_shows_degradation() -> None:
    """Fewer theta bits lose increments, fewer velocity bits leave the wire's envelope;
    every row stays inside the budget predicted for its own word length."""
    s = word_length_sweep("ramp", BASELINE["ramp"], 10.0, theta_fracs=(40, 24, 14),
                          vel_fracs=(21, 15))
    th = {r["bits"]: r for r in s["theta_frac"]["rows"]}
    vel = {r["bits"]: r for r in s["vel_frac"]["rows"]}
    for r in [*th.values(), *vel.values()]:
        assert r["within_predicted_budget"], r
    assert th[40]["within_envelope"] and th[40]["lost_increment_share"] < 1e-6
    assert th[14]["lost_increment_share"] > th[24]["lost_increment_share"] > 1e-6
    assert not th[14]["within_envelope"] and th[14]["theta_diff_max"] > 10 * th[40][
        "theta_diff_max"]
    assert s["theta_frac"]["degrades_at"] >= 14
    assert vel[21]["within_envelope"] and not vel[15]["within_envelope"]
    assert s["vel_frac"]["degrades_at"] == 15


def test_compare_with_the_c_step(tmp_path: Path) -> None:
    """--c-step: the C library in the loop gives the Python model's numbers exactly."""
    lib = build(tmp_path / "b") / "libfc.so"
    c = run_compare("step", BASELINE["step"], 3.0, c_step=True, c_library=lib)
    py = run_compare("step", BASELINE["step"], 3.0)
    assert c["fixed_step"].startswith("C")
    assert c["shadow"] == py["shadow"] and c["tracking"] == py["tracking"]
