"""The controllers by name (controller.law.registry) and the spec that builds either
arithmetic (controller.fixed.registry)."""

from __future__ import annotations

import pytest

from controller.fixed.compensator import FixedAdaptiveCompensator
from controller.fixed.registry import FIXED_CONTROLLERS, ControlSpec, build_controller
from controller.law.adaptive import AdaptiveCompensator
from controller.law.reference import Tone
from controller.law.registry import CONTROLLERS


def test_every_controller_builds_and_steps() -> None:
    from controller.law.base import RefSample

    for name in CONTROLLERS:
        c = build_controller(ControlSpec("step", name, 500.0))
        assert c.dt == 1 / 500.0
        u = c.step(0.0, 0.0, RefSample(1.0, 0.0, 0.0))
        assert u > 0 and set(c.telemetry())


def test_fixed_arithmetic_builds_the_twin_with_its_pe() -> None:
    pe = (Tone(0.01, 2.0),)
    c = build_controller(ControlSpec("ramp", "adaptive", 1000.0, pe, arith="fixed"))
    assert isinstance(c, FixedAdaptiveCompensator) and c.pe == pe and c.generates_pe
    assert isinstance(build_controller(ControlSpec("ramp", "adaptive")), AdaptiveCompensator)
    assert set(FIXED_CONTROLLERS) <= set(CONTROLLERS)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"task": "circle"}, "unknown task"), ({"controller": "lqr"}, "unknown controller"),
    ({"arith": "double"}, "arith must be"), ({"controller": "pid", "arith": "fixed"},
                                             "no fixed-point twin"),
])
def test_spec_rejects_what_it_cannot_build(kwargs: dict, match: str) -> None:
    base = {"task": "step", "controller": "adaptive"}
    with pytest.raises(ValueError, match=match):
        ControlSpec(**{**base, **kwargs})


def test_spec_reference_carries_the_pe() -> None:
    spec = ControlSpec("step", "adaptive", pe=(Tone(0.02, 5.0),))
    ref = spec.reference()
    assert ref.nominal(0.05).xd == 1.0 and ref.sample(0.05).xd == pytest.approx(1.02)
