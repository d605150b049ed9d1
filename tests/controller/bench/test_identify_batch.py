"""The batched identification loop against the one-by-one one: every axis' trace bit
for bit, in both profiles; the array wire models element by element against the scalar
ones (ties, saturation, signed zeros)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.bench.closed_loop import WireModel
from controller.bench.identify_batch import run_identification_batch
from controller.bench.identify_run import run_identification
from controller.bus.canopen.cia402 import AxisScaling
from controller.law.experiments import IdentifySettings, Window, plan_experiments
from plant_emulator.plant.params import PlantParams

SHORT = IdentifySettings(n_speeds=6, ramp_rate=4.0, rest=0.2, presliding_periods=3)
AXES = [PlantParams(m=2.5, alpha0=0.6, alpha1=0.9, v0=3e-3, b=1.2),
        PlantParams(m=7.0, alpha0=2.0, alpha1=1.2, v0=2e-3, b=5.0, sigma0=3e5),
        PlantParams()]


@pytest.mark.parametrize("profile", ["cia402", "friction-hil"])
def test_each_axis_is_its_one_by_one_run_bit_for_bit(profile: str) -> None:
    plan = plan_experiments(Window(force_limit=4.0), SHORT, dt=1e-3)
    traces, programs, info = run_identification_batch(plan, AXES, profile)
    assert len(traces) == len(AXES) == len(programs)
    for axis, trace, program in zip(AXES, traces, programs, strict=True):
        alone, one, info_alone = run_identification(plan, axis, profile)
        assert info == info_alone
        assert trace.names == alone.names
        for name in alone.names:
            np.testing.assert_array_equal(trace[name], alone[name], err_msg=name)
        assert program.know == one.know  # what each program learnt of its axis


def _values(scale: float) -> np.ndarray:
    """Ties and near-ties at `scale` steps, signed zeros, tiny, large and saturating."""
    g = np.random.default_rng(7)
    k = g.integers(-10**6, 10**6, 2000).astype(float)
    return np.concatenate([
        k * scale, (k + 0.5) * scale, (k - 0.5) * scale, np.nextafter((k + 0.5) * scale, 0),
        g.normal(0, 1, 2000), g.normal(0, 1e-6, 2000), [0.0, -0.0, 1e-300, -1e-300],
        [1e9, -1e9, 3.0e3, -3.0e3, math.inf, -math.inf]])


@pytest.mark.parametrize("which", ["can", "cia402"])
def test_array_wire_models_equal_the_scalar_ones(which: str) -> None:
    scaling = AxisScaling()
    wire = WireModel.can() if which == "can" else WireModel.cia402(scaling)
    assert wire.feedback_batch is not None and wire.force_batch is not None
    for scale in (2.0**-21, 1e-7, scaling.newton_per_permille, 2.0**-16):
        vals = _values(scale)
        finite = vals[np.isfinite(vals)]
        xs, vs = wire.feedback_batch(finite, finite[::-1].copy())
        for a, b, x, v in zip(xs.tolist(), vs.tolist(), finite.tolist(),
                              finite[::-1].tolist(), strict=True):
            ex, ev = wire.feedback(x, v)
            assert (a, math.copysign(1, a)) == (ex, math.copysign(1, ex)), x
            assert (b, math.copysign(1, b)) == (ev, math.copysign(1, ev)), v
        us = wire.force_batch(vals)
        for a, u in zip(us.tolist(), vals.tolist(), strict=True):
            e = wire.force(u)
            assert (a, math.copysign(1, a)) == (e, math.copysign(1, e)), u
