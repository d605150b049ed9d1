"""The friction phenomena of thesis chapter 2 (sections 2.1-2.2.3), checked
on the model: the scalar friction functions driven kinematically (velocity imposed, the
bristle state z integrated with scipy Radau at rtol 1e-9) and the real fixed-step `Plant`.

Every threshold is derived from the model equations; the derivation is in the comment next
to the assertion. Measured figures are printed (`pytest -s`) so a drift shows before a
failure.

A property of the thesis' h(v) = max(|v|, vc) (eq. 2.4) that shapes several tests: at rest
the bristle rate is sigma0 vc / g(0) = 6.7 1/s, not 0, so a sustained force below the
static level does not hold the mass still; it creeps at the velocity where
F_ss(v) = b v + (v / vc) g(v) equals the force (|v| < vc = 1e-4 m/s). The original LuGre
h(v) = |v| (variant "lugre_h") has true presliding without creep.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize_scalar

from plant_emulator.plant.friction import bristle_rate, f_steady, friction_force, z_dot, z_steady
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState

P = PlantParams()
DT = 1e-3  # the HIL loop period (1 kHz reference rate); the plant holds the force over it (ZOH)
RATE_PRE = 0.1  # N/s: slow force ramp, 1.5 N in 15 s = 100 bristle relaxation times (0.15 s)


# --------------------------------------------------------------------------- helpers


def spec_f_ss(p: PlantParams, v: float) -> float:
    """F_ss(v) = b v + sat(v) (alpha0 + alpha1 exp(-(v/v0)^2)), (eq. 2.8-2.9)
    independently of plant_emulator.plant.friction."""
    s = max(-1.0, min(1.0, v / p.vc))
    return p.b * v + s * (p.alpha0 + p.alpha1 * math.exp(-((v / p.v0) ** 2)))


def spec_g(p: PlantParams, v: float) -> float:
    """g(v) = alpha0 + alpha1 exp(-(v/v0)^2) (eq. 2.4)."""
    return p.alpha0 + p.alpha1 * math.exp(-((v / p.v0) ** 2))


def kinematic_friction(p: PlantParams, velocity: Callable[[float], float], t_end: float,
                       t_eval: np.ndarray, z0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Velocity imposed: integrate dz/dt = v - sigma0 h(v) z / g(v) (stiff; Radau with the
    exact Jacobian, rtol 1e-9) and return v and F = sigma0 z + sigma1 dz/dt + b v at t_eval."""
    sol = solve_ivp(lambda t, z: [z_dot(p, velocity(t), z[0])], (0.0, t_end), [z0],
                    method="Radau", jac=lambda t, z: [[-bristle_rate(p, velocity(t))]],
                    rtol=1e-9, atol=1e-15, t_eval=t_eval)
    assert sol.success, sol.message
    v = np.array([velocity(t) for t in sol.t])
    f = np.array([friction_force(p, vi, zi) for vi, zi in zip(v, sol.y[0], strict=True)])
    return v, f


def kinematic_steady_friction(p: PlantParams, v: float) -> float:
    """Friction at constant imposed v after 40 bristle time constants from z = 0."""
    t_end = 40.0 / bristle_rate(p, v)  # residual transient exp(-40) ~ 4e-18 of z_ss
    return float(kinematic_friction(p, lambda t: v, t_end, np.array([t_end]))[1][0])


@dataclass
class Run:
    """Sampled plant trajectory (values at the end of each step; u is the force held over
    the step that ends there)."""

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    z: np.ndarray
    u: np.ndarray
    f: np.ndarray


def simulate(p: PlantParams, force: Callable[[PlantState], float], dt: float, t_end: float,
             state: PlantState | None = None,
             stop: Callable[[PlantState], bool] | None = None) -> Run:
    """Step the real Plant with force(state) held over each dt, until t_end or stop(state)."""
    plant = Plant(p)
    s = state or PlantState()
    rows: list[tuple[float, float, float, float, float, float]] = []
    n = round((t_end - s.t) / dt)
    for _ in range(n):
        u = force(s)
        s = plant.advance(s, u, dt)
        rows.append((s.t, s.x, s.v, s.z, u, plant.friction(s)))
        if stop is not None and stop(s):
            break
    a = np.array(rows)
    return Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5])


def ramp(rate: float, dt: float, cap: float = math.inf) -> Callable[[PlantState], float]:
    """Force ramp u = rate t (value at mid-step, so the ZOH staircase straddles the ramp)."""
    return lambda s: min(rate * (s.t + 0.5 * dt), cap)


# ------------------------------------------------------- 1. steady state, Stribeck dip

STEADY_V = [s * v for v in (5e-5, 1e-4, 3e-4, 1e-3, 2e-3, 3e-3, 1e-2, 1e-1) for s in (1, -1)]


@pytest.mark.parametrize("v", STEADY_V)
def test_steady_state_friction_is_f_ss(v: float) -> None:
    """Thesis eq. 2.6-2.9 (fig. 2-1, 2-4): with the velocity held constant, z settles to
    z_ss and the friction to F_ss(v) = b v + sat(v)(alpha0 + alpha1 exp(-(v/v0)^2)),
    including the sat band |v| < vc of the thesis' modified h (fig. 2-4) and both signs."""
    f_sim = kinematic_steady_friction(P, v)
    f_spec = spec_f_ss(P, v)
    print(f"v={v:+.0e}: F={f_sim:+.12f}  F_ss={f_spec:+.12f}  err={f_sim - f_spec:+.1e}")
    # Radau at rtol 1e-9 on z (|z| <= 1.5e-5 m) -> |dF| ~ sigma0 * 1e-9 * z = 1.5e-9 N
    # per step; 1e-7 N leaves room for global error accumulation, and is 1e-5 of the
    # smallest F tested.
    assert abs(f_sim - f_spec) < 1e-7
    # the library's closed form is the same formula (algebraically exact)
    assert f_steady(P, v) == pytest.approx(f_spec, rel=1e-12, abs=1e-15)
    assert z_steady(P, v) * P.sigma0 == pytest.approx(f_spec - P.b * v, rel=1e-12)


def test_stribeck_dip() -> None:
    """Thesis section 2.1.2 and fig. 2-1: the steady-state curve dips (Stribeck effect)
    from the static level alpha0 + alpha1 near v = 0 to about alpha0, then rises with b v.
    The dip's minimum and depth are located on the kinematically simulated curve and
    compared with the analytic ones of F_ss."""
    grid = np.geomspace(P.vc, 0.1, 31)
    f_grid = np.array([kinematic_steady_friction(P, v) for v in grid])
    i = int(np.argmin(f_grid))
    assert 0 < i < len(grid) - 1, "the minimum must be interior: a dip, not a monotone curve"
    res = minimize_scalar(lambda v: kinematic_steady_friction(P, v),
                          bounds=(grid[i - 1], grid[i + 1]), method="bounded",
                          options={"xatol": 1e-9})
    v_min, f_min = float(res.x), float(res.fun)
    # analytic: dF_ss/dv = b - 2 alpha1 (v / v0^2) exp(-(v/v0)^2) = 0 beyond the peak
    v_star = brentq(lambda v: P.b - 2 * P.alpha1 * v / P.v0**2 * math.exp(-((v / P.v0) ** 2)),
                    P.v0, 10 * P.v0)
    f_peak = float(f_grid[0])  # F_ss peaks at v = vc (sat = 1, Stribeck term largest)
    print(f"dip: F_peak={f_peak:.6f} N at vc, minimum F={f_min:.6f} N at v={v_min:.4e} m/s "
          f"(analytic {v_star:.4e}), F(0.1)={f_grid[-1]:.4f} N")
    # F_ss is flat at its minimum (F'' ~ 2.4e3 N s^2/m^2), so a 1e-9 N error in F moves the
    # located minimum by ~ sqrt(2e-9 / 2.4e3) ~ 1e-6 m/s: 1 % of v* is far outside that
    assert v_min == pytest.approx(v_star, rel=1e-2)
    assert f_peak == pytest.approx(spec_f_ss(P, P.vc), abs=1e-7)
    # depth of the dip: alpha1 (exp(-(vc/v0)^2) - exp(-(v*/v0)^2)) - b (v* - vc) = 0.4939 N,
    # i.e. almost the whole Stribeck share alpha1 is lost
    depth = f_peak - f_min
    assert depth == pytest.approx(spec_f_ss(P, P.vc) - spec_f_ss(P, v_star), abs=1e-6)
    assert depth > 0.95 * P.alpha1 - P.b * v_star
    assert f_grid[-1] > f_min + 0.9 * P.b * (grid[-1] - v_min)  # viscous rise beyond
    # odd symmetry of the model (sign(v) sat(v) structure): the dip mirrors for v < 0
    assert kinematic_steady_friction(P, -v_min) == pytest.approx(-f_min, abs=1e-7)


@pytest.mark.parametrize("u", [1.01, 1.05, 1.2, -1.05])
def test_constant_force_slides_at_rising_branch_velocity(u: float) -> None:
    """Thesis eq. 2.8-2.9 through the real Plant: under a constant force above the dip
    minimum the mass settles at the velocity where F_ss(v) = u on the rising (viscous,
    stable) branch, b v + g(v) = u."""
    v_root = math.copysign(brentq(lambda v: spec_f_ss(P, v) - abs(u), 3 * P.v0, 10.0), u)
    v_init = 2 * v_root  # start sliding above the root, bristles at their steady state
    t_end = 60.0
    run = simulate(P, lambda s: u, DT, t_end, PlantState(v=v_init, z=z_steady(P, v_init)))
    v_end = float(run.v[-1])
    err = (v_end - v_root) / v_root
    print(f"u={u:+.2f} N: v_end={v_end:+.12f}  root={v_root:+.12f}  rel err={err:.2e}")
    # dv/dt = (u - F_ss(v)) / m linearised at the root: slope dF_ss/dv = b (the Stribeck
    # term is exp(-(v/v0)^2) < 1e-270 here), so the transient is (v_init - v_root)
    # exp(-b t / m); plus the stepper's rtol 1e-8 (the root is an exact fixed point)
    bound = abs(v_init - v_root) / abs(v_root) * math.exp(-P.b * t_end / P.m) * 2 + 1e-8
    assert abs(err) < bound
    assert run.f[-1] == pytest.approx(u, abs=1e-6)  # force balance


@pytest.mark.parametrize("u", [0.5, 1.0, 1.4])
def test_substatic_force_creeps_at_sat_band_velocity(u: float) -> None:
    """Thesis eq. 2.4-2.5 and fig. 2-4 (h(v) = vc for |v| <= vc): F_ss is continuous and
    linear through v = 0, so a constant force below the static level has a steady state
    with motion, the creep velocity F_ss(v) = u inside the sat band (0, vc). With the
    original LuGre h = |v| the same force leaves the mass at rest (presliding only).
    The force is ramped in at 0.1 N/s and then held (a step of 1.4 N breaks the mass
    loose: the break-away force falls with the force rate, see below)."""
    v_creep = brentq(lambda v: spec_f_ss(P, v) - u, 1e-15, P.vc)
    t_hold = u / RATE_PRE
    run = simulate(P, ramp(RATE_PRE, DT, u), DT, t_hold + 5.0)
    err = (run.v[-1] - v_creep) / v_creep
    print(f"u={u} N: creep v={run.v[-1]:.6e} (root {v_creep:.6e}), "
          f"x={run.x[-1]:.3e} m after {run.t[-1]:.1f} s")
    # the slowest mode near rest is the bristle relaxation sigma0 vc / g = 6.7 1/s: 5 s
    # after the ramp its residue is exp(-33) relative, below the stepper's rtol 1e-8
    assert abs(err) < 1e-7
    assert 0 < v_creep < P.vc
    # the mass keeps moving: x grows by v_creep per second once settled
    assert run.x[-1] - run.x[-1001] == pytest.approx(v_creep * 1.0, rel=1e-6)

    lugre = simulate(P.with_(h_kind="lugre"), ramp(RATE_PRE, DT, u), DT, t_hold + 5.0)
    # h = |v| makes v = 0, z = u / sigma0 an equilibrium: once the ramp stops the
    # presliding motion decays (50 Hz oscillator, damping ratio 0.5) and the mass stops
    assert abs(lugre.v[-1]) < 1e-12
    assert lugre.z[-1] == pytest.approx(u / P.sigma0, rel=1e-6)


# --------------------------------------------------------------- 2. presliding

U_PRE = 0.95 * P.f_static  # 1.425 N


def test_presliding_lugre_h_is_micro_displacement() -> None:
    """Thesis section 2.1.1 and eq. 2.10-2.12 (presliding displacement, rising static
    friction): a force ramped slowly to 95 % of F_static is balanced by the bristles; the
    displacement is microscopic, of order F / sigma0, and there is no gross sliding.
    Variant lugre_h (h = |v|) has no creep, so the displacement is bristle deflection
    alone; after the ramp continues past F_static the mass breaks away."""
    p = P.with_(h_kind="lugre")
    run = simulate(p, ramp(RATE_PRE, DT, U_PRE), DT, U_PRE / RATE_PRE)
    # quasi-static with v > 0: dz/dx = 1 - sigma0 z / g, F ~ sigma0 z = u, g ~ g(0) (v <
    # 1e-4 v0): x = -(g / sigma0) ln(1 - u / g) = 4.49e-5 m at u = 0.95 g. Neglected:
    # sigma1 dz/dt ~ sigma1 R / sigma0 = 3e-4 N, which moves x by (dx/du) 3e-4 =
    # 3e-4 / (sigma0 (1 - u/g)) = 6e-8 m (0.14 %): 1 % tolerance.
    g0 = spec_g(p, 0.0)
    x_pred = -(g0 / p.sigma0) * math.log(1 - U_PRE / g0)
    print(f"lugre_h presliding: x={run.x[-1]:.4e} m (pred {x_pred:.4e}), "
          f"z sigma0={run.z[-1] * p.sigma0:.5f} N, max v={np.max(np.abs(run.v)):.2e} m/s")
    assert run.x[-1] == pytest.approx(x_pred, rel=1e-2)
    assert run.x[-1] < 5e-5  # micro: a few F_static / sigma0 = 1.5e-5 m
    assert run.z[-1] * p.sigma0 == pytest.approx(U_PRE, abs=1e-3)  # friction balances u
    # no gross sliding: velocity stays well below the Stribeck velocity (dx/dt = R / (sigma0
    # (1 - u/g)) = 2e-5 m/s at the end of the ramp)
    assert np.max(np.abs(run.v)) < 0.1 * p.v0
    _assert_breaks_away(p, run)


def test_presliding_thesis_h_is_elastic_plus_creep() -> None:
    """Thesis section 2.1.1, eq. 2.4 and 2.10-2.12 with the thesis' h (nominal plant): the
    bristles carry the ramped force (z = u / sigma0, micro deflection) but because
    h(0) = vc the bristles also relax at sigma0 vc / g, so the mass creeps at
    v = R / sigma0 + vc u / g (< vc): the displacement is u / sigma0 + (vc / g) int u dt.
    No gross sliding until F_static is passed, then break-away."""
    run = simulate(P, ramp(RATE_PRE, DT, U_PRE), DT, U_PRE / RATE_PRE)
    # linear regime |v| < vc: dz/dt = v - (sigma0 vc / g) z with sigma0 z ~ u, hence
    # x = u/sigma0 + vc u^2 / (2 R g); g ranges over [g(vc), g(0)] = [1.4950, 1.5] (0.3 %)
    # and the neglected sigma1 dz/dt is 3e-5 N: 1 % tolerance
    g_mid = 0.5 * (spec_g(P, 0.0) + spec_g(P, P.vc))
    x_elastic = U_PRE / P.sigma0
    x_creep = P.vc * U_PRE**2 / (2 * RATE_PRE * g_mid)
    v_pred = RATE_PRE / P.sigma0 + P.vc * U_PRE / g_mid
    v_max = float(np.max(np.abs(run.v)))
    print(f"thesis-h presliding: x={run.x[-1]:.4e} m (elastic {x_elastic:.3e} + creep "
          f"{x_creep:.3e}), z={run.z[-1]:.4e} m, max v={v_max:.3e} m/s (pred {v_pred:.3e})")
    assert run.z[-1] * P.sigma0 == pytest.approx(U_PRE, abs=1e-3)  # bristles carry u
    assert run.z[-1] < 5e-5  # bristle deflection is micro (~ F / sigma0)
    assert run.x[-1] == pytest.approx(x_elastic + x_creep, rel=1e-2)
    assert v_max == pytest.approx(v_pred, rel=1e-2)
    assert v_max < P.vc  # stays in the sat band: creep, 10x below the Stribeck velocity
    _assert_breaks_away(P, run)


def _assert_breaks_away(p: PlantParams, pre: Run) -> None:
    """Continue the ramp past F_static to 1.1 F_static, then hold: gross sliding."""
    u_cap = 1.1 * p.f_static
    state = PlantState(pre.x[-1], pre.v[-1], pre.z[-1], pre.u[-1], pre.t[-1])
    run = simulate(p, ramp(RATE_PRE, DT, u_cap), DT, u_cap / RATE_PRE + 1.0, state,
                   stop=lambda s: s.x > 1e-2)
    moved = run.x[-1] - pre.x[-1]
    i_slip = int(np.argmax(run.v > p.v0))
    print(f"  break-away: v > v0 at u={run.u[i_slip]:.4f} N, moved {moved:.2e} m")
    # u - F >= 1.1 F_static - max F_ss > 0.15 N for 1 s: gross sliding ~ 0.07 m >> 1e-3 m
    assert moved > 1e-3
    assert run.v[-1] > 10 * p.v0


# --------------------------------------------------- 3. break-away force vs force rate


def breakaway_force(p: PlantParams, rate: float) -> float:
    """Break-away force: the peak friction force while the applied force rises at `rate`
    from rest (Newton: F = u - m dv/dt, so F peaks where friction stops keeping up and the
    mass starts to accelerate away). The ZOH step is small enough that u rises by at most
    1e-4 N per step; the run stops at gross sliding (v > 50 v0)."""
    dt = min(DT, 1e-4 / rate)
    run = simulate(p, ramp(rate, dt), dt, 10.0 * p.f_static / rate,
                   stop=lambda s: s.v > 50 * p.v0)
    assert run.v[-1] > 50 * p.v0, "no break-away"
    return float(np.max(run.f))


def test_breakaway_force_falls_as_force_rate_rises() -> None:
    """Thesis section 2.1.1 ("as the applied force rate is increased ... the breakaway force
    is reduced") and the remark after eq. 2.12 (varying breakaway force); also the LuGre
    paper (Canudas de Wit et al. 1995, ref. [4]). Rates up to sigma0 v0 / 3 = 30 N/s,
    the range in which the bristle loading velocity R / sigma0 stays below v0."""
    rates = [0.01, 0.1, 1.0, 3.0, 10.0, 30.0]
    forces = [breakaway_force(P, r) for r in rates]
    f_ss_max = spec_f_ss(P, P.vc)  # quasi-static break-away: the top of F_ss, at v = vc
    print("break-away F vs rate: " + ", ".join(
        f"{r:g} N/s: {f:.4f} N" for r, f in zip(rates, forces, strict=True)))
    assert all(a > b for a, b in itertools.pairwise(forces)), forces
    # slow limit: friction lags the quasi-static curve by about (relaxation time) x rate,
    # tau = g(0) / (sigma0 vc) = 0.15 s, so |F_b - max F_ss| < tau R
    tau = spec_g(P, 0.0) / (P.sigma0 * P.vc)
    for r, f in zip(rates[:2], forces[:2], strict=True):
        assert abs(f - f_ss_max) < tau * r, (r, f, f_ss_max)
    # at R = sigma0 v0 merely loading the bristles (sigma0 dz/dt = R, and dz/dt <= v)
    # takes a slip velocity of v0, where g has lost 63 % of the Stribeck share:
    # F_b < g(v0) + b v0 = 1.184 N
    f_fast = breakaway_force(P, P.sigma0 * P.v0)
    print(f"break-away at sigma0 v0 = {P.sigma0 * P.v0:g} N/s: {f_fast:.4f} N")
    assert f_fast < spec_g(P, P.v0) + P.b * P.v0


# ---------------------------------------------------------------- 4. hysteresis

# Fig. 2-5 axes: velocity 0.5e-3 .. 2.5e-3 m/s, F 1 .. 1.4 N, z 0.5e-5 .. 1.5e-5 m, so the
# imposed velocity is v = 1.5e-3 + 1e-3 sin(2 pi f t) (never reversing; peak 2.5 v0).
V_MEAN, V_AMP = 1.5e-3, 1e-3


def loop_width(p: PlantParams, freq: float, cycles: int = 4, points: int = 4000
               ) -> tuple[float, float]:
    """Max and min over v of F_acc(v) - F_dec(v) on the last of `cycles` periods, on the
    velocities within 95 % of the amplitude (branches interpolated at the same v)."""
    w = 2 * math.pi * freq
    t_end = cycles / freq
    t = np.linspace((cycles - 1) / freq, t_end, points + 1)
    v, f = kinematic_friction(p, lambda s: V_MEAN + V_AMP * math.sin(w * s), t_end, t,
                              z0=z_steady(p, V_MEAN))
    phase = np.mod(w * t, 2 * math.pi)
    acc = (phase < 0.5 * math.pi) | (phase > 1.5 * math.pi)  # dv/dt > 0: accelerating
    grid = np.linspace(V_MEAN - 0.95 * V_AMP, V_MEAN + 0.95 * V_AMP, 401)
    ia, idc = np.argsort(v[acc]), np.argsort(v[~acc])
    diff = (np.interp(grid, v[acc][ia], f[acc][ia])
            - np.interp(grid, v[~acc][idc], f[~acc][idc]))
    return float(np.max(diff)), float(np.min(diff))


def test_hysteresis_loops_widen_with_frequency() -> None:
    """Thesis section 2.1.4 and fig. 2-5: with the velocity varied sinusoidally, friction
    lags velocity; the accelerating branch lies above the decelerating one and the loop
    widens with frequency. The low-frequency width is checked against the first-order lag
    of z, and the widening over 0.5 .. 10 Hz (below the bristle corner frequency)."""
    freqs = [0.1, 0.5, 1.0, 2.0, 5.0, 10.0]
    widths = {f: loop_width(P, f) for f in freqs}
    print("loop width vs f: " + ", ".join(f"{f:g} Hz: {w[0]:.5f} N" for f, w in widths.items()))
    # first-order lag: z = z_ss(v) - (1/phi) dz_ss/dt with phi = sigma0 v / g, so
    # F = F_ss(v) - (g / (sigma0 v) - sigma1 / sigma0) g'(v) dv/dt and the branches at one v
    # differ by 2 (g/(sigma0 v) - sigma1/sigma0) |g'(v)| w sqrt(A^2 - (v - V)^2); the
    # neglected terms are O((w tau)^2) with tau <= g(v)/(sigma0 v) = 28 ms: at 0.1 Hz,
    # (w tau)^2 = 3e-4, so 1 % tolerance.
    grid = np.linspace(V_MEAN - 0.95 * V_AMP, V_MEAN + 0.95 * V_AMP, 2001)
    gv = np.array([spec_g(P, v) for v in grid])
    dg = -2 * P.alpha1 * grid / P.v0**2 * np.exp(-((grid / P.v0) ** 2))
    lag = gv / (P.sigma0 * grid) - P.sigma1 / P.sigma0
    w_lo = 2 * math.pi * freqs[0]
    pred = float(np.max(2 * lag * np.abs(dg) * w_lo * np.sqrt(V_AMP**2 - (grid - V_MEAN) ** 2)))
    assert widths[freqs[0]][0] == pytest.approx(pred, rel=1e-2)
    for f, (_, w_min) in widths.items():
        # upper curve = acceleration (the Stribeck curve falls as v rises, F lags above it)
        assert w_min > 0, f"decelerating branch above accelerating one at {f} Hz"
    wide = [widths[f][0] for f in freqs]
    assert all(a < b for a, b in itertools.pairwise(wide)), wide
    # the loops of successive periods lie on top of each other (fig. 2-5): periodic
    assert loop_width(P, 2.0, cycles=3)[0] == pytest.approx(widths[2.0][0], rel=1e-6)


# ---------------------------------------------------------------- 5. stick-slip

K_SPRING, V_PULL = 2.0, 0.1  # N/m, m/s: the LuGre paper's stick-slip case


def static_model_period(p: PlantParams) -> tuple[float, float, float]:
    """Stick-slip period of the same spring-mass with the static friction law: break-away
    when the spring force reaches max F_ss, slip with Coulomb + viscous friction
    (m dv/dt = u - alpha0 - b v, du/dt = k (V - v)) until v = 0, then stick while the
    spring reloads at k V. Returns (period, stick time, peak slip velocity)."""
    f_b = spec_f_ss(p, p.vc)

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        u, v = y
        return [K_SPRING * (V_PULL - v), (u - p.alpha0 - p.b * v) / p.m]

    def stopped(_t: float, y: np.ndarray) -> float:
        return float(y[1])

    stopped.terminal = True  # type: ignore[attr-defined]
    stopped.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, 100.0), [f_b, 0.0], events=stopped, rtol=1e-10, atol=1e-12,
                    max_step=1e-2)
    t_slip = float(sol.t_events[0][0])
    u_stop = float(sol.y_events[0][0][0])
    t_stick = (f_b - u_stop) / (K_SPRING * V_PULL)
    return t_slip + t_stick, t_stick, float(np.max(sol.y[1]))


def test_stick_slip_limit_cycle() -> None:
    """Thesis section 2.1.3, fig. 2-2 and "stick slip limit cycling" (section 2.2.3): a mass
    pulled through a spring (k = 2 N/m, end moving at 0.1 m/s) alternates stick (spring
    loads, friction rises to match) and slip (break-away, the spring unloads) on a stable
    limit cycle. The force k (0.1 t - x) is applied per 1 ms step (ZOH, the HIL rate: the
    spring force changes by at most k v_max dt = 7e-4 N within a step)."""
    run = simulate(P, lambda s: K_SPRING * (V_PULL * s.t - s.x), DT, 100.0)
    thr = 10 * P.v0  # slip onset: v up through 0.01 m/s (creep <= vc, slip peak ~0.37 m/s)
    i = np.nonzero((run.v[1:] > thr) & (run.v[:-1] <= thr))[0]
    onsets = run.t[i] + (thr - run.v[i]) / (run.v[i + 1] - run.v[i]) * DT  # interpolated
    periods = np.diff(onsets)[2:]  # drop the start-up cycles (spring initially unloaded)
    p_est, stick_est, v_slip_est = static_model_period(P)
    mean, jitter = float(np.mean(periods)), float(np.std(periods))
    print(f"stick-slip: {len(periods)} periods, mean {mean:.4f} s, std {jitter:.2e} s "
          f"(rel {jitter / mean:.1e}); static-model estimate {p_est:.4f} s "
          f"(stick {stick_est:.3f} s, v max {v_slip_est:.4f} m/s); "
          f"onset spring force {np.mean(run.u[i[2:]]):.4f} N, v max {run.v.max():.4f} m/s")
    assert len(periods) >= 10
    # a limit cycle repeats: with interpolated onsets the period scatter is far below one
    # step (an irregular or decaying motion would scatter by a fraction of a second)
    assert jitter < DT
    # the static model misses the break-away lowering at this loading rate (0.2 N/s ->
    # F_b ~ 1.48 instead of 1.495, see the rate test: 1.3 % of the period), creep during
    # stick (loading slowed by v_creep / V <= vc / V = 0.1 %) and the bristle transients
    # at break-away and stop: 5 % budget
    assert mean == pytest.approx(p_est, rel=5e-2)
    # each cycle has a stick phase (|v| < vc, creep only) and a slip phase: existence
    # checks at half the static-model durations / speeds
    for a, b in itertools.pairwise(i[2:]):
        cyc = np.abs(run.v[a:b]) < P.vc
        edges = np.flatnonzero(np.diff(np.concatenate(([0], cyc.astype(int), [0]))))
        longest = float(np.max(edges[1::2] - edges[::2])) * DT
        assert longest > 0.5 * stick_est
        assert np.max(run.v[a:b]) > 0.5 * v_slip_est
