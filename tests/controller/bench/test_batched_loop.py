"""The batched closed loop (controller.bench.batched_loop) against the one-by-one run: every
controller it takes on every plant variant, trace and summary bit for bit; streamed
figures equal to `summarize`; results independent of the chunk a scenario runs in."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.bench.batch import run_batch
from controller.bench.batched_loop import run_batched_loop, unbatched
from controller.bench.chunks import plan_chunks, run_chunk, run_one
from controller.bench.metrics import ESTIMATES, estimate_drift
from controller.bench.scenario import Scenario, run_scenario
from controller.law.batched import TELEMETRY
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.law.registry import CONTROLLERS
from plant_emulator.plant.params import VARIANTS, variant

#: Per controller: a task, p.e. and parameters that exercise it (stick-slip, hunting,
#: sliding; the adaptive with all its robust modifications in one of the two).
CASES = {
    "pid": ("step", (Tone(0.02, 5.0),), ControllerParams()),
    "static": ("ramp", (), ControllerParams(detune=-0.1)),
    "adaptive": ("step", (Tone(0.02, 5.0),), ControllerParams()),
    "observer": ("sine", (Tone(0.01, 2.0),), ControllerParams()),
}


def _grid(duration: float) -> list[Scenario]:
    out = []
    for name, (task, pe, params) in CASES.items():
        for v in VARIANTS:
            out.append(Scenario(task, name, duration, pe=pe, plant=variant(v), variant=v,
                                params=params))
    out.append(Scenario("sine_fast", "adaptive", duration, pe=(Tone(0.004, 2.0),
                                                                Tone(0.001, 5.0, 0.3)),
                        params=ControllerParams(theta0_scale=1.5, sigma_mod=0.1,
                                                dead_zone=1e-5, projection=True)))
    return out


@pytest.fixture(scope="module")
def pairs() -> list[tuple[Scenario, tuple, tuple]]:
    grid = _grid(3.0)
    results, traces = run_batched_loop(grid, keep_traces=True)
    assert traces is not None
    return [(s, (r, tr), run_scenario(s)) for s, r, tr in zip(grid, results, traces,
                                                               strict=True)]


def test_the_batch_takes_every_float_controller() -> None:
    assert set(CASES) == set(CONTROLLERS) == set(TELEMETRY)


def test_every_trace_is_its_one_by_one_run_bit_for_bit(pairs: list) -> None:
    """The bound asked for is 1e-9 m in x; the batch gives the same bits, every
    column (x, v, z, u, F, references, estimates, observer state)."""
    worst: dict[tuple[str, str], float] = {}
    for s, (_, batched), (alone, _) in pairs:
        assert batched.names == alone.names
        for name in alone.names:
            assert np.array_equal(batched[name].view(np.int64), alone[name].view(np.int64)), \
                (s.controller, s.variant, name)
        worst[(s.controller, s.variant)] = float(np.max(np.abs(batched["x"] - alone["x"])))
    print("max |dx| per controller and variant:", worst)
    assert max(worst.values()) == 0.0


def test_streamed_figures_are_the_summary_of_the_trace(pairs: list) -> None:
    for s, (result, _), (alone, summary) in pairs:
        assert result.error == ""
        assert result.summary.metrics == summary.metrics, (s.controller, s.variant)
        assert result.summary.to_json() | {"wall_time_s": 0} == \
            summary.to_json() | {"wall_time_s": 0}
        assert result.estimate_drift == estimate_drift(alone)
        if s.controller == "adaptive":
            assert result.final_estimates == {n: float(alone[n][-1]) for n in ESTIMATES}
            assert result.estimate_drift > 0.0
        assert result.internal_steps >= summary.n_steps


def test_results_do_not_depend_on_the_chunk() -> None:
    """Chunks of 1, 3 and all, in this process and over two: the same bits."""
    grid = [dataclasses.replace(s, duration=0.6) for s in _grid(0.6)[::3]]
    whole = run_chunk(grid, True)
    for size, workers in ((1, 1), (3, 1), (3, 2), (len(grid), 2)):
        got = run_batch(grid, workers=workers, chunk_size=size)
        for a, b in zip(whole, got, strict=True):
            assert a.summary.metrics == b.summary.metrics
            assert (a.estimate_drift, a.final_estimates) == (b.estimate_drift,
                                                            b.final_estimates)


def test_fixed_point_falls_back_to_one_by_one() -> None:
    fixed = Scenario("step", "adaptive", 0.5, pe=(Tone(0.02, 5.0),), arith="fixed")
    assert "fixed-point" in (unbatched(fixed) or "")
    float_ = dataclasses.replace(fixed, arith="float")
    chunks = plan_chunks([float_, fixed, float_], chunk_size=8)
    assert [(c.indices, c.batched) for c in chunks] == [((0, 2), True), ((1,), False)]
    got = run_batch([float_, fixed, float_], workers=1)
    assert got[1].summary.metrics == run_one(fixed).summary.metrics
    assert got[1].summary.arith == "fixed"
    with pytest.raises(ValueError, match="cannot be batched"):
        run_batched_loop([fixed])


def test_scenarios_of_other_rates_and_durations_run_in_their_own_groups() -> None:
    a = Scenario("ramp", "pid", 0.5)
    b = Scenario("ramp", "pid", 0.5, rate_hz=500.0)
    c = Scenario("ramp", "pid", 0.3)
    got = run_batch([a, b, c], workers=1)
    for s, r in zip((a, b, c), got, strict=True):
        assert r.summary.metrics == run_scenario(s)[1].metrics
    with pytest.raises(ValueError, match="one rate and one duration"):
        run_batched_loop([a, b])


def test_a_diverging_scenario_is_reported_not_fatal() -> None:
    ok = Scenario("step", "pid", 0.2)
    bad = Scenario("step", "pid", 0.2, params=ControllerParams(kp=1e307, force_limit=1e308))
    got = run_batch([ok, bad], workers=1, strict=False)
    assert got[0].error == "" and got[0].summary.metrics == run_scenario(ok)[1].metrics
    assert got[1].summary is None and "diverged" in got[1].error
    with pytest.raises(FloatingPointError, match="scenario 1: plant integration diverged"):
        run_batch([ok, bad], workers=1)
