"""Fixed-point model (controller.fixed.step): golden vectors word for word, the
Controller protocol, parameter conversion, p.e. inside the step, lost theta increments."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from controller.analysis.error_budget import reference_error_bound
from controller.fixed.compensator import FixedAdaptiveCompensator, fixed_params
from controller.fixed.qformat import ACC_MAX, FACC, FDTG, FF, FINV, FPB, FS, FUSE, FX
from controller.fixed.step import (
    FcInput,
    FcOutput,
    FcParams,
    FcState,
    fc_init,
    fc_pe_reference,
    fc_step,
    flatten,
    unflatten,
)
from controller.fixed.vectors import format_vectors, parse_vectors, replay_python
from controller.law.adaptive import AdaptiveCompensator
from controller.law.base import RefSample
from controller.law.params import ControllerParams
from controller.law.reference import PersistentExcitation, Reference, Tone, task

VECTORS = sorted((Path(__file__).resolve().parents[3] / "firmware_ref" / "vectors")
                 .glob("*.csv"))


@pytest.mark.parametrize("path", VECTORS, ids=[p.stem for p in VECTORS])
def test_python_model_equals_golden_vectors(path: Path) -> None:
    """Every output and state word of every step, as recorded in the golden file."""
    golden = parse_vectors(path.read_text())
    assert len(golden.inputs) >= 2000
    ours = replay_python(golden)
    assert ours.outputs == golden.outputs
    assert ours.states == golden.states
    assert format_vectors(ours) == path.read_text()  # and the file round-trips


def test_golden_vectors_exercise_the_branches() -> None:
    """Clamp, projection, dead zone, saturation and phase wrap all occur in the vectors."""
    vs = {p.stem: parse_vectors(p.read_text()) for p in VECTORS}
    rob = vs["step_robust"]
    forces = [o.force for o in rob.outputs]
    assert rob.params.force_limit in forces and -rob.params.force_limit in forces
    thetas = [s.theta for s in rob.states]
    assert any(rob.params.theta_lo in t for t in thetas), "lower projection bound hit"
    assert any(rob.params.theta_hi in t for t in thetas), "upper projection bound hit"
    assert any(0 < abs(o.s) <= rob.params.dead_zone for o in rob.outputs), "dead zone hit"
    assert rob.params.dtgs[0] > 0 and rob.params.n_tones == 2
    vc_raw = FX.to_raw(1e-4)
    speeds = [abs(i.v) for v in vs.values() for i in v.inputs]
    assert sum(s < vc_raw for s in speeds) > 10 and max(speeds) > vc_raw, "both sides of vc"
    for name, v in vs.items():
        assert min(i.v for i in v.inputs) < 0 < max(i.v for i in v.inputs), name
        ph = [s.phase[0] for s in v.states]
        assert any(b < a for a, b in itertools.pairwise(ph)), f"{name}: phase wraps"
    assert vs["sine_pe_late"].state.integ != 0 and vs["sine_pe_late"].state.phase[0] != 0


def test_flatten_roundtrip() -> None:
    fp = fixed_params(pe=(Tone(0.01, 2.0, 0.5),))
    for obj in (fp, fc_init(fp), FcInput(1, -2, 3, -4, 5), FcOutput(-7, 8, -9)):
        assert unflatten(type(obj), flatten(obj)) == obj
    assert len(flatten(fp)) == 44 and len(flatten(fc_init(fp))) == 8


def test_params_converted_from_controller_params_at_run_time() -> None:
    """Nothing hard-coded: the integer struct follows whatever ControllerParams holds."""
    base = ControllerParams()
    tuned = dataclasses.replace(base, gamma=2.5 * base.gamma + 1.0, q1=3.0, q3=0.5,
                                v0=1.1 * base.v0, kd=7.0)
    dt = 5e-4
    fp = fixed_params(tuned, dt)
    from controller.law.lyapunov import pb_row

    pb = pb_row(tuned.kp, tuned.kd, tuned.ki, tuned.q_diag)
    assert fp.pb == tuple(FPB.to_raw(x) for x in pb)
    assert fp.dtg == tuple(FDTG.to_raw(dt * g) for g in tuned.gamma_diag)
    assert fp.inv_v0 == FINV.to_raw(1.0 / tuned.v0)
    assert fp.theta0 == tuple(FACC.to_raw(t) for t in tuned.theta0)
    assert fp != fixed_params(base, dt)


@pytest.mark.parametrize("change, match", [
    ({"kp": 5000.0}, "kp"), ({"gamma": 5000.0}, "gamma"), ({"theta0_scale": 300.0}, "theta0"),
    ({"v0": 1e-6}, "1/v0"),
])
def test_params_out_of_range_rejected(change: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        fixed_params(dataclasses.replace(ControllerParams(), **change))


def test_pe_limits() -> None:
    with pytest.raises(ValueError, match="at most 4"):
        fixed_params(pe=tuple(Tone(0.001, 1.0 + i) for i in range(5)))
    with pytest.raises(ValueError, match="Nyquist"):
        fixed_params(pe=(Tone(0.001, 600.0),))
    with pytest.raises(ValueError, match="amplitude"):
        fixed_params(pe=(Tone(2000.0, 1.0),))


def test_controller_protocol_and_reset() -> None:
    pe = (Tone(0.02, 5.0),)
    c = FixedAdaptiveCompensator(pe=pe)
    f = AdaptiveCompensator()
    ref = Reference(task("step"))
    first = [c.step(0.0, 0.0, ref.sample(k * c.dt)) for k in range(50)]
    assert set(c.telemetry()) == set(f.telemetry())
    c.reset()
    assert c.state == fc_init(c.fixed)
    assert [c.step(0.0, 0.0, ref.sample(k * c.dt)) for k in range(50)] == first
    assert all(u == FF.to_float(FF.to_raw(u)) for u in first)  # Q15.16 values


def test_boundary_quantisation_rounds_half_away() -> None:
    c = FixedAdaptiveCompensator()
    lsb = FX.lsb
    c.step(2.5 * lsb, -2.5 * lsb, RefSample(0.5 * lsb, -0.5 * lsb, 1e9))
    assert c.last_input == FcInput(3, -3, 1, -1, 2**31 - 1)


def test_pe_inside_the_step_equals_the_float_reference() -> None:
    """Fixed: Reference(task) + pe=tones in the step; float: Reference(task, PE(tones)).
    Equal within the derived reference bound over 50 s, for several tones and phases."""
    tones = (Tone(0.01, 2.0), Tone(0.02, 5.0, 1.0), Tone(0.005, 10.0, -2.0),
             Tone(0.001, 3.0, 4.0))
    dt, n = 1e-3, 50_000
    fp = fixed_params(dt=dt, pe=tones)
    bound = reference_error_bound(fp, dt, tones, n)
    nominal = task("sine")
    float_ref = Reference(nominal, PersistentExcitation(tones))
    phase = list(fc_init(fp).phase)
    worst = np.zeros(3)
    for k in range(n):
        t = k * dt
        nom = nominal.sample(t)
        xd, vd, ad = fc_pe_reference(fp, phase, FX.to_raw(nom.xd), FX.to_raw(nom.vd),
                                     FX.to_raw(nom.ad))
        if k % 5:
            continue
        r = float_ref.sample(t)
        err = np.abs(np.array([FX.to_float(xd) - r.xd, FX.to_float(vd) - r.vd,
                               FX.to_float(ad) - r.ad]))
        assert np.all(err <= bound[:, k]), (k, err, bound[:, k])
        worst = np.maximum(worst, err / bound[:, k])
    assert np.all(worst > 0.05)  # the bound is of the right size, not vacuous


SMALL_S_PARAMS = dataclasses.replace(ControllerParams(), gamma=10.0, gamma_a0=1.0)


def _small_s_run(theta_frac: int, steps: int = 2000) -> tuple[float, float]:
    """Constant tiny tracking error at |v| > vc: returns the alpha0 change (fixed, float)."""
    p = SMALL_S_PARAMS
    dt = 1e-3
    c = FixedAdaptiveCompensator(p, dt, theta_frac=theta_frac)
    f = AdaptiveCompensator(p, dt)
    v = 0.01  # w1 = sat(v) = 1, exp(-(v/v0)^2) = 0
    x = FX.to_float(FX.to_raw(0.3))
    ex = FX.to_float(3)  # 3 LSB: s ~ pb1 * 1.4e-6, increment dt gamma s ~ 1e-8 per step
    ref = RefSample(x + ex, v, 0.0)
    a0_fixed, a0_float = c.telemetry()["alpha0_hat"], f.theta[1]
    for _ in range(steps):
        c.step(x, v, ref)
        f.step(x, v, ref)
    return c.telemetry()["alpha0_hat"] - a0_fixed, f.theta[1] - a0_float


def test_theta_needs_its_fraction_bits() -> None:
    """dt gamma w s ~ 1e-8 per step: a Q7.24 theta register (the telemetry word) loses every
    increment and the estimate never moves; the Q23.40 accumulator follows the float law."""
    steps = 2000
    moved40, moved_float = _small_s_run(FACC.frac_bits, steps)
    moved24, _ = _small_s_run(FUSE.frac_bits, steps)
    assert moved_float > 1e-5
    assert moved_float / steps < FUSE.lsb / 2  # each increment is below half an LSB of Q.24
    assert moved24 == 0.0
    # Q.40: off only by the rounding of s and w s (half an LSB of Q6.25 each) per step
    dtg = FDTG.to_float(fixed_params(SMALL_S_PARAMS).dtg[1])
    assert abs(moved40 - moved_float) <= steps * (dtg * 1.01 * FS.lsb + FACC.lsb)


def test_step_is_total_on_corrupt_state() -> None:
    """Out-of-range state words are clamped on entry (no overflow anywhere)."""
    fp = fixed_params(pe=(Tone(0.01, 2.0),))
    bad = FcState(2**63 - 1, (-(2**63), 2**63 - 1, 0), (2**32 - 1, 0, 0, 0))
    st, out = fc_step(fp, bad, FcInput(2**31 - 1, -(2**31), -(2**31), 2**31 - 1, 0))
    assert abs(st.integ) <= ACC_MAX and all(abs(t) <= ACC_MAX for t in st.theta)
    assert abs(out.force) <= fp.force_limit
    assert isinstance(fp, FcParams) and st.phase[0] == (2**32 - 1 + fp.pe_inc[0]) % 2**32
    assert math.isfinite(FF.to_float(out.force))
