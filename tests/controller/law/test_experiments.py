"""The identification plan: inside the window, zero force at every segment's end, refusals."""

from __future__ import annotations

import pytest

from controller.law.experiments import (
    IdentificationProgram,
    IdentifySettings,
    PlanError,
    Window,
    plan_experiments,
)


def test_plan_fits_the_window_and_covers_the_stribeck_range() -> None:
    w = Window(-0.1, 0.1, 0.5, 5.0)
    plan = plan_experiments(w)
    lo, hi = plan.reach()
    assert w.x_min + w.margin <= plan.x_start + lo and plan.x_start + hi <= w.x_max - w.margin
    speeds = [s.params["speed"] for s in plan.segments if s.kind == "stribeck"]
    assert min(speeds) == pytest.approx(IdentifySettings().v_lo)
    assert max(speeds) <= 0.8 * w.v_max
    kinds = {s.kind for s in plan.segments}
    assert kinds == {"rest", "ramp", "pulse", "stribeck", "mass", "presliding"}
    assert plan.segments[0].start == 0
    for a, b in zip(plan.segments, plan.segments[1:], strict=False):
        assert b.start == a.end


def test_window_too_small_is_refused_with_the_room_named() -> None:
    with pytest.raises(PlanError, match="too small for the Stribeck curve"):
        plan_experiments(Window(-0.002, 0.002, 0.5, 5.0, margin=0.001))


def test_program_refuses_a_start_outside_the_planned_room() -> None:
    plan = plan_experiments(Window())
    prog = IdentificationProgram(plan)
    assert prog.step_at(0, 0.095, 0.0) == 0.0  # 95 mm: the + moves need 90 mm of room
    assert prog.refused and "window" in prog.refused
    assert all(prog.step_at(k, 0.095, 0.0) == 0.0 for k in range(1, 2000))


def test_every_segment_ends_at_zero_force_and_ramps_stay_below_the_limit() -> None:
    plan = plan_experiments(Window(force_limit=2.0))
    prog = IdentificationProgram(plan)
    ends = {s.end - 1 for s in plan.segments}
    for k in range(plan.ticks):
        u = prog.step_at(k, 0.0, 0.0)  # an axis that never moves
        assert abs(u) <= plan.window.force_max
        if k in ends:
            assert u == 0.0
    assert prog.know.breakaway == {}  # never moved: no breakaway recorded
