"""Trajectories and p.e. (controller.law.reference): exact derivatives, tones, parsing."""

from __future__ import annotations

import math

import pytest

from controller.law.base import RefSample
from controller.law.reference import (
    TASKS,
    PersistentExcitation,
    Ramp,
    Reference,
    Sine,
    Step,
    Tone,
    reference_for,
    task,
)


@pytest.mark.parametrize("name", ["ramp", "sine", "sine_fast", "step"])
def test_derivatives_are_consistent(name: str) -> None:
    """vd and ad are the exact derivatives of xd (central differences agree to 1e-6)."""
    ref = Reference(task(name), PersistentExcitation((Tone(0.01, 2.0, 0.3),)))
    h = 1e-5
    for t in (0.37, 1.5, 7.25):
        a, b, c = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        assert (c.xd - a.xd) / (2 * h) == pytest.approx(b.vd, abs=1e-6)
        assert (c.vd - a.vd) / (2 * h) == pytest.approx(b.ad, abs=1e-4)


def test_tasks_are_the_thesis_ones() -> None:
    assert TASKS["ramp"] == Ramp(0.02) and TASKS["step"] == Step(1.0)
    assert TASKS["sine"] == Sine(0.05, 0.5) and TASKS["sine_fast"] == Sine(0.05, 1.0)
    assert task("step").sample(0.0) == RefSample(1.0, 0.0, 0.0)
    with pytest.raises(KeyError, match="unknown task"):
        task("circle")


def test_pe_adds_to_all_three_and_nominal_stays_clean() -> None:
    tone = Tone(0.01, 2.0)
    ref = Reference(Ramp(0.02), PersistentExcitation((tone,)))
    t = 0.125  # a quarter period of 2 Hz: sin = 1
    s, n = ref.sample(t), ref.nominal(t)
    assert n == RefSample(0.02 * t, 0.02, 0.0)
    assert s.xd - n.xd == pytest.approx(0.01)
    assert s.vd - n.vd == pytest.approx(0.0, abs=1e-12)
    assert s.ad - n.ad == pytest.approx(-0.01 * (2 * math.pi * 2) ** 2)


@pytest.mark.parametrize(("text", "tone"), [("0.01@2", Tone(0.01, 2.0)),
                                            ("0.02@5@1.5", Tone(0.02, 5.0, 1.5))])
def test_tone_parse(text: str, tone: Tone) -> None:
    assert Tone.parse(text) == tone


@pytest.mark.parametrize("text", ["0.01", "x@2", "0.01@0", "0.01@-1", "nan@2", "1@2@3@4"])
def test_tone_parse_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        Tone.parse(text)


class _Firmware:
    generates_pe = True


class _Float:
    pass


def test_reference_for_gives_the_firmware_twin_the_nominal_reference() -> None:
    ref = Reference(Ramp(0.02), PersistentExcitation((Tone(0.01, 2.0),)))
    assert reference_for(_Firmware(), ref, 0.125) == ref.nominal(0.125)  # type: ignore[arg-type]
    assert reference_for(_Float(), ref, 0.125) == ref.sample(0.125)  # type: ignore[arg-type]
