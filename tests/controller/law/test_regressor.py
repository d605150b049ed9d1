"""The regression vector (controller.law.regressor): the controller's own sat of eq. 2.5
equals the plant model's, and w(v) of eq. 3.4."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from controller.law.regressor import regressor, sat, static_friction_estimate
from plant_emulator.plant import friction


@given(st.floats(-1.0, 1.0, allow_nan=False), st.floats(1e-6, 1e-2))
def test_sat_is_the_models_eq_2_5(v: float, vc: float) -> None:
    assert sat(v, vc) == friction.sat(v, vc)


def test_regressor_and_estimate() -> None:
    w = regressor(2e-3, 1e-3, 1e-4)
    assert w == (2e-3, 1.0, math.exp(-4.0))
    assert regressor(5e-5, 1e-3, 1e-4)[1] == 0.5  # inside the sat band: v / vc
    theta = (0.4, 1.0, 0.5)
    assert static_friction_estimate(theta, 2e-3, 1e-3, 1e-4) == \
        0.4 * 2e-3 + 1.0 + 0.5 * math.exp(-4.0)
