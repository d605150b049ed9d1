"""P.e. levels (definition 3.3.1) and the section 4.6 bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.analysis.pe import (
    best_rate_ratio,
    decay_rate,
    disturbance_bounds,
    f_p_min,
    gram_levels,
    inradius,
    integral_level,
    lyapunov_margins,
    max_pe_level,
    max_scaling_factor,
    max_subinterval_width,
    pe_degree_ok,
    pe_verdict,
    regressor_array,
    section_4_6_report,
    why_infeasible,
)
from controller.law.lyapunov import design
from controller.law.regressor import regressor

T = np.arange(0.0, 20.0, 1e-3)


def test_regressor_array_matches_scalar_regressor() -> None:
    v = np.array([-0.02, -1e-3, -5e-5, 0.0, 3e-5, 1e-4, 2e-3])
    expected = np.array([regressor(x, 1e-3, 1e-4) for x in v])
    assert np.allclose(regressor_array(v, 1e-3, 1e-4), expected, rtol=1e-15, atol=0)


def test_constant_velocity_is_not_exciting() -> None:
    v = np.full_like(T, 0.02)  # w = [v, 1, ~0] constant: rank one
    g = gram_levels(T, v, delta0=1.0)
    assert np.max(g.levels) < 1e-12
    assert not g.verdict(1e-6).sufficiently_exciting
    assert np.max(integral_level(T, v, T0=4.0, delta0=0.5).levels) == 0.0


def test_slow_sine_without_pe_is_not_exciting_on_short_windows() -> None:
    v = 0.025 * np.cos(0.5 * T)  # task 2: zero crossings 6.3 s apart
    assert np.min(gram_levels(T, v, delta0=2.0).levels) < 1e-6


def test_ramp_with_pe_tone_is_exciting() -> None:
    w = 4 * math.pi
    v = 0.02 + 0.01 * w * np.cos(w * T)  # ramp + 1 cm at 2 Hz (chapter 5.1.1)
    g = gram_levels(T, v, delta0=1.0)
    assert np.min(g.levels) > 1e-4
    assert g.verdict(1e-4).sufficiently_exciting
    assert np.min(integral_level(T, v, T0=2.0, delta0=0.25).levels) > 0.0


def test_gram_level_equals_direct_integral() -> None:
    v = 0.003 * np.sin(3.0 * T)
    g = gram_levels(T, v, delta0=2.0, stride=2.0)
    w = regressor_array(v[:2000], 1e-3, 1e-4)
    m = w.T @ w * 1e-3
    assert g.levels[0] == pytest.approx(np.linalg.eigvalsh(m)[0] / 2.0, rel=1e-9)


def test_inradius_of_known_bodies() -> None:
    assert inradius(np.eye(3)) == pytest.approx(1 / math.sqrt(3))  # octahedron
    cube = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    assert inradius(cube) == pytest.approx(1.0)
    assert inradius(np.array([[1.0, 0, 0], [2.0, 0, 0]])) == 0.0  # degenerate


def test_verdict_threshold() -> None:
    assert pe_verdict(np.array([0.3, 0.2]), 0.2).sufficiently_exciting
    assert not pe_verdict(np.array([0.3, 0.19]), 0.2).sufficiently_exciting
    with pytest.raises(ValueError):
        pe_verdict(np.array([]), 0.1)


def test_disturbance_bounds_baseline() -> None:
    b = disturbance_bounds(1.0, 0.5, 1e5, math.sqrt(1e5), 1e-4)
    assert b.eps_max == pytest.approx(3e-5)
    assert b.d_max == pytest.approx(1e5 * math.sqrt(1e5) * 3e-5)
    assert b.nu_max == pytest.approx(3.0 * (1 + math.sqrt(1e5) * 1e-4))


def test_condition_i_fails_at_baseline_and_holds_without_lipschitz_part() -> None:
    d = design(3.0, 6.0, 4.0)
    b = disturbance_bounds(1.0, 0.5, 1e5, math.sqrt(1e5), 1e-4)
    assert not lyapunov_margins(d, b.d_max).condition_i
    m0 = lyapunov_margins(d, 0.0)
    assert m0.condition_i
    assert m0.gamma_prime == pytest.approx(2 * d.lambda_p[1] / d.lambda_q_min)


def test_best_rate_ratio_below_twice_decay_rate() -> None:
    a = design(3.0, 6.0, 4.0).a
    alpha = decay_rate(a)
    assert alpha == pytest.approx(0.2043, abs=1e-4)
    best = best_rate_ratio(a, starts=2)
    d = design(3.0, 6.0, 4.0)
    assert d.lambda_q_min / d.lambda_p[1] <= best + 1e-9 <= 2 * alpha + 1e-9


def test_stribeck_component_makes_step_1_vacuous() -> None:
    assert f_p_min(1.5e-4, 1e-3, 1e-4) == pytest.approx(math.exp(-0.0225))
    assert f_p_min(0.146, 1e-3, 1e-4) == 0.0
    assert max_subinterval_width(0.0, 3.0) == 0.0
    assert max_scaling_factor(0.5, 2.0, 0.1, 4.0) == pytest.approx(0.25 / 0.8)
    assert max_scaling_factor(1.0, 0.1, 0.1, 1.0) == 1.0
    assert pe_degree_ok(2.0, 0.1, 0.2, 1.0, 1.0) and not pe_degree_ok(1.0, 0.1, 0.2, 1.0, 1.0)


def test_a_constant_velocity_sets_no_limit_in_steps_1_and_3() -> None:
    """The ramp without p.e. has vdot_max = 0: no bound on delta0 or k (was 1 / 0)."""
    assert max_subinterval_width(1.0, 0.0) == math.inf
    assert max_subinterval_width(0.0, 0.0) == math.inf
    assert max_scaling_factor(0.5, 0.0, 0.1, 4.0) == 1.0
    with pytest.raises(ValueError, match="vdot_max"):
        max_subinterval_width(1.0, -1.0)
    with pytest.raises(ValueError, match="vdot_max"):
        max_scaling_factor(1.0, math.nan, 0.1, 1.0)


def test_section_4_6_report_baseline_is_infeasible() -> None:
    r = section_4_6_report(design(3.0, 6.0, 4.0), 1.0, 0.5, 1e5, math.sqrt(1e5), 1e-3, 1e-4,
                           v_d_max=0.146, v_max=0.146, vdot_max=2.96)
    assert not r.feasible
    assert r.ratio_needed > 1e3 * r.best_ratio
    assert r.eps0_required_bounded_only > 10 * r.eps0_max_possible
    assert r.eps0_max_possible == pytest.approx(max_pe_level(0.146))
    # INFEASIBLE alone says nothing: each failing condition is named with its numbers
    why = why_infeasible(r, 1e-3)
    assert why[0].startswith("condition (i) fails") and f"{r.ratio_needed:.4g}" in why[0]
    assert "No p.e. changes this" in why[0]
    assert why[1].startswith("condition (ii) fails") and \
        f"{r.eps0_required_bounded_only:.4g}" in why[1] and "0.146 m/s" in why[1]
    assert why[2].startswith("step 1 fails") and "146 v0" in why[2]
    assert why[3].startswith("no p.e. amplitude or frequency")
