"""Monte-Carlo studies (controller.analysis.montecarlo): the --vary grammar, draws fixed
by the seed, samples checked before any run, percentiles and worst samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.analysis.montecarlo import (
    StudyError,
    Vary,
    check_varies,
    draw_samples,
    parse_vary,
    run_study,
    sample_scenarios,
    simulate_command,
)
from controller.bench.scenario import Scenario
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from plant_emulator.plant.params import variant


def test_the_vary_grammar() -> None:
    v = parse_vary("plant.v0=normal:1e-3:1e-4")
    assert (v.key, v.dist, v.args) == ("plant.v0", "normal", (1e-3, 1e-4))
    assert parse_vary("controller.gamma=lognormal:10:0.5").args == (10.0, 0.5)
    assert parse_vary("plant.stribeck=choice:gauss:lorentz").args == ("gauss", "lorentz")
    assert parse_vary("controller.projection=choice:true:false").args == (True, False)


@pytest.mark.parametrize(("text", "message"), [
    ("plant.v0", "is not SCOPE.NAME=DIST:ARGS"),
    ("drive.v0=normal:1:1", "unknown scope 'drive'"),
    ("plant.vv0=normal:1:1", "unknown plant parameter 'vv0'"),
    ("plant.v0=gauss:1:1", "unknown distribution 'gauss'"),
    ("plant.v0=normal:1", "normal takes two numbers"),
    ("plant.v0=normal:x:1", "needs numbers"),
    ("plant.v0=normal:1:-1", "standard deviation must be >= 0"),
    ("plant.v0=uniform:2:1", "LOW <= HIGH"),
    ("plant.v0=lognormal:0:1", "MEDIAN > 0"),
    ("plant.v0=normal:inf:1", "finite"),
    ("plant.stribeck=normal:1:1", "is not a number; use choice"),
    ("plant.stribeck=choice:gauss:cauchy", "'cauchy' is not one of"),
    ("plant.v0=choice:", "choice needs values"),
])
def test_bad_vary_items_are_named(text: str, message: str) -> None:
    with pytest.raises(StudyError, match=message):
        parse_vary(text)


def test_varies_checked_as_a_whole() -> None:
    with pytest.raises(StudyError, match="at least one"):
        check_varies([])
    with pytest.raises(StudyError, match="varied twice"):
        check_varies([parse_vary("plant.v0=normal:1e-3:0"), parse_vary("plant.v0=uniform:0:1")])
    with pytest.raises(StudyError, match="--samples must be >= 1"):
        draw_samples([parse_vary("plant.v0=normal:1e-3:0")], 0, 1)


def test_draws_are_the_seeds_and_follow_their_distributions() -> None:
    varies = [parse_vary("plant.v0=normal:1e-3:1e-4"), parse_vary("plant.alpha1=uniform:0.4:0.6"),
              parse_vary("controller.gamma=lognormal:10:0.5"),
              parse_vary("plant.stribeck=choice:gauss:lorentz")]
    a = draw_samples(varies, 4000, 7)
    assert a == draw_samples(varies, 4000, 7) and a != draw_samples(varies, 4000, 8)
    v0 = np.array([s["plant.v0"] for s in a])
    a1 = np.array([s["plant.alpha1"] for s in a])
    g = np.array([s["controller.gamma"] for s in a])
    assert abs(np.mean(v0) - 1e-3) < 1e-5 and abs(np.std(v0) - 1e-4) < 5e-6
    assert a1.min() >= 0.4 and a1.max() <= 0.6 and abs(np.mean(a1) - 0.5) < 0.01
    assert abs(np.median(g) - 10.0) < 0.5 and abs(np.std(np.log(g)) - 0.5) < 0.02
    assert {s["plant.stribeck"] for s in a} == {"gauss", "lorentz"}
    # one Generator, parameter after parameter: the first column alone is the same draw
    alone = draw_samples(varies[:1], 4000, 7)
    assert [s["plant.v0"] for s in alone] == list(v0)


def test_a_sample_the_plant_refuses_is_named_before_anything_runs() -> None:
    base = Scenario("step", "adaptive", 1.0)
    varies = [parse_vary("plant.alpha1=normal:0.05:0.1")]
    with pytest.raises(StudyError, match=r"sample \d+ \(plant.alpha1=-.*must be finite and >= 0"):
        sample_scenarios(base, draw_samples(varies, 200, 1))


def test_the_command_of_a_sample_names_everything_exactly() -> None:
    base = Scenario("step", "adaptive", 2.5, 500.0, (Tone(0.04, 5.0, 0.25),),
                    variant("combined_5_3"), variant="combined_5_3",
                    overrides={"controller.gamma": 5.0})
    cmd = simulate_command(base, {"plant.v0": 0.1 + 0.2, "controller.projection": True})
    assert cmd == ("friction-hil simulate --task step --controller adaptive --duration 2.5 "
                   "--rate 500.0 --pe 0.04@5.0@0.25 --variant combined_5_3 --set "
                   "controller.gamma=5.0 --set plant.v0=0.30000000000000004 --set "
                   "controller.projection=true --json")


def test_percentiles_and_worst_samples() -> None:
    base = Scenario("step", "pid", 1.0)
    study = run_study(base, [parse_vary("controller.kp=uniform:1:6")], 12, 3, workers=1)
    rms = study.values("rms_error_m")
    assert len(rms) == 12 and len(set(rms.tolist())) == 12
    p = study.percentiles()["rms_error_m"]
    assert p["p0"] == rms.min() and p["p100"] == rms.max()
    assert p["p50"] == pytest.approx(float(np.median(rms)), rel=1e-15)
    worst = study.worst(3)["rms_error_m"]
    assert [w["rms_error_m"] for w in worst] == sorted(rms.tolist(), reverse=True)[:3]
    assert worst[0]["command"].startswith("friction-hil simulate --task step")
    summary = study.summary(3)
    assert summary["samples_ok"] == 12 and summary["failed"] == []
    assert summary["study"]["vary"] == ["controller.kp=uniform:1:6"]
    assert not math.isnan(study.rows[0]["estimate_drift"])


def test_a_diverged_sample_is_a_failed_row_not_a_failed_study() -> None:
    base = Scenario("step", "pid", 0.2, params=ControllerParams(force_limit=1e308))
    v = Vary("controller", "kp", "choice", (3.0, 1e307), "controller.kp=choice:3:1e307")
    study = run_study(base, [v], 6, 0, workers=1)
    bad = [r for r in study.rows if r["status"] != "ok"]
    assert bad and all("diverged" in r["status"] for r in bad)
    assert all(r["controller.kp"] == 1e307 for r in bad)
    assert len(study.summary()["failed"]) == len(bad)
    assert len(study.values("rms_error_m")) == 6 - len(bad)


def test_distributions_axis_offset_does_not_cover_the_label() -> None:
    """A tight spread's offset text (1e-5+5.3526) sat on the `[cm]` label."""
    from controller.analysis.montecarlo import distribution_figure

    base = Scenario("step", "pid", 0.5)
    study = run_study(base, [parse_vary("controller.kp=uniform:3:3.0001")], 12, 1, workers=1)
    fig = distribution_figure(study)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    ax = fig.axes[0]
    offset = ax.xaxis.get_offset_text()
    assert offset.get_text()  # the spread is tight enough to need an offset
    a = offset.get_window_extent(renderer)
    b = ax.xaxis.label.get_window_extent(renderer)
    assert not (a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1)
