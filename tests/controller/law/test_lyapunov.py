"""Lyapunov design of the adaptive law (eq. 3.9-3.10)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.law.lyapunov import B_E, design, error_matrix, is_hurwitz, lyapunov_p, pb_row


def test_error_matrix_is_the_spec_companion_form() -> None:
    a = error_matrix(kp=3.0, kd=6.0, ki=4.0)
    assert a.tolist() == [[0, 1, 0], [0, 0, 1], [-4, -3, -6]]
    # characteristic polynomial s^3 + kd s^2 + kp s + ki
    assert np.allclose(np.poly(a), [1.0, 6.0, 3.0, 4.0])


def test_error_matrix_matches_closed_loop_error_dynamics() -> None:
    """e3' = xd'' - (uL - 0) for m = 1, F = F_hat: the last row of A."""
    kp, kd, ki = 3.0, 6.0, 4.0
    e = np.array([0.3, -0.2, 0.7])  # [integral, ex, ev]
    ad = 1.5
    u_lin = ad + kd * e[2] + kp * e[1] + ki * e[0]
    e3_dot = ad - u_lin
    assert error_matrix(kp, kd, ki)[2] @ e == pytest.approx(e3_dot)


def test_baseline_p_solves_lyapunov_equation() -> None:
    d = design(3.0, 6.0, 4.0)
    assert d.residual() < 1e-12
    assert np.array_equal(d.p, d.p.T)
    assert np.min(np.linalg.eigvalsh(d.p)) > 0
    assert d.pb_row == pytest.approx(tuple(B_E @ d.p), abs=0)
    assert d.pb_row == pytest.approx((0.125, 0.6785714285714286, 0.19642857142857142))


@settings(max_examples=60, deadline=None)
@given(kp=st.floats(0.5, 50), kd=st.floats(0.5, 50), ki_frac=st.floats(0.01, 0.95),
       q=st.tuples(st.floats(0.01, 100), st.floats(0.01, 100), st.floats(0.01, 100)))
def test_p_solves_lyapunov_for_any_stable_gains(kp: float, kd: float, ki_frac: float,
                                                q: tuple[float, float, float]) -> None:
    ki = ki_frac * kp * kd  # Routh: kd kp > ki > 0
    d = design(kp, kd, ki, q)
    scale = max(1.0, float(np.max(np.abs(d.p))) * max(kp, kd, ki))
    assert d.residual() < 1e-9 * scale
    assert np.min(np.linalg.eigvalsh(d.p)) > 0
    assert pb_row(kp, kd, ki, q) == d.pb_row


def test_unstable_gains_rejected() -> None:
    assert not is_hurwitz(error_matrix(3.0, 6.0, 20.0))  # ki > kp kd
    with pytest.raises(ValueError, match="Hurwitz"):
        design(3.0, 6.0, 20.0)


def test_non_positive_q_rejected() -> None:
    a = error_matrix(3.0, 6.0, 4.0)
    with pytest.raises(ValueError, match="positive definite"):
        lyapunov_p(a, np.diag([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="positive definite"):
        lyapunov_p(a, np.array([[1.0, 2.0, 0], [0, 1.0, 0], [0, 0, 1.0]]))


@pytest.mark.parametrize(("gains", "q"), [((3.0, 6.0, 4.0), (1.0, 1.0, 1.0)),
                                          ((5.0, 6.0, 4.0), (1.0, 1.0, 10.0)),
                                          ((3.0, 8.0, 2.0), (2.0, 1.0, 1.0))])
def test_exact_solve_agrees_with_scipy_and_is_correctly_rounded(gains, q) -> None:
    """The rational solve equals scipy's Bartels-Stewart to a few ulps, and for the
    thesis gains it is the exact P (b_e^T P = [1/8, 19/28, 11/56] for Q = I)."""
    from fractions import Fraction

    from scipy.linalg import solve_continuous_lyapunov

    from controller.law.lyapunov import solve_lyapunov

    a = error_matrix(*gains)
    qm = np.diag(q)
    p = solve_lyapunov(a, qm)
    ref = solve_continuous_lyapunov(a.T, -qm)
    assert np.max(np.abs(p - ref)) <= 1e-14 * np.max(np.abs(ref))
    assert np.array_equal(p, p.T)
    if gains == (3.0, 6.0, 4.0) and q == (1.0, 1.0, 1.0):
        assert pb_row(*gains) == tuple(float(Fraction(n, d)) for n, d in
                                       ((1, 8), (19, 28), (11, 56)))


def test_for_a_mass_the_design_is_that_of_the_gains_over_m_forced_through_b_e_over_m(
        ) -> None:
    """m e3' = -ki e1 - kp e2 - kd e3 + (F - F_hat): with the gains scaled by m = 2.5
    (exact in binary), A and P are the thesis' and the row is the thesis' over m. Before,
    the row of a unit mass with gains 7.5, 15, 10 was used: A with other poles."""
    m = 2.5
    unit, massive = design(3.0, 6.0, 4.0), design(7.5, 15.0, 10.0, mass=m)
    assert np.array_equal(massive.a, unit.a) and np.array_equal(massive.p, unit.p)
    assert pb_row(7.5, 15.0, 10.0, mass=m) == tuple(x / m for x in pb_row(3.0, 6.0, 4.0))
    assert pb_row(7.5, 15.0, 10.0, mass=m) != pb_row(7.5, 15.0, 10.0)
    # the error dynamics of the mass: e3' = (xd'' m - uL) / m with uL = m xd'' + PID
    e, ad = np.array([0.3, -0.2, 0.7]), 1.5
    u_lin = m * ad + 15.0 * e[2] + 7.5 * e[1] + 10.0 * e[0]
    assert massive.a[2] @ e == pytest.approx(ad - u_lin / m)
    assert massive.b.tolist() == [0.0, 0.0, 1.0 / m]
    assert design(3.0, 6.0, 4.0, mass=1.0).pb_row == unit.pb_row  # m = 1: the same bits
    with pytest.raises(ValueError, match="mass must be > 0"):
        design(3.0, 6.0, 4.0, mass=0.0)
