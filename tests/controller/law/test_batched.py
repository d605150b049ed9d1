"""The control laws over N scenarios (controller.law.batched): each scenario's command
and telemetry are bit for bit its Python law's, for every law, task and p.e."""

from __future__ import annotations

import numpy as np
import pytest

from controller.law.batched import MAX_TONES, TELEMETRY, LawBatch, LawSpec, unbatched_reason
from controller.law.params import ControllerParams
from controller.law.reference import TASKS, PersistentExcitation, Reference, Tone, task
from controller.law.registry import CONTROLLERS

PARAMS = {
    "pid": ControllerParams(force_limit=2.0),
    "static": ControllerParams(detune=-0.1),
    "adaptive": ControllerParams(gamma=30.0, theta0_scale=1.5, sigma_mod=0.1,
                                 dead_zone=1e-4, projection=True, theta_max=0.9),
    "observer": ControllerParams(observer_k=20.0),
}


def _specs() -> list[LawSpec]:
    tones = [(), (Tone(0.02, 5.0),), (Tone(0.0025, 2.0), Tone(0.0025, 3.0, 0.4))]
    out = []
    for name in CONTROLLERS:
        for t in TASKS:
            for pe in tones:
                out.append(LawSpec(name, PARAMS[name], 1e-3,
                                   Reference(task(t), PersistentExcitation(pe))))
    return out


def test_every_law_task_and_pe_is_its_python_law_bit_for_bit() -> None:
    specs = _specs()
    assert {s.controller for s in specs} == set(TELEMETRY) == set(CONTROLLERS)
    batch = LawBatch(specs)
    laws = [CONTROLLERS[s.controller](s.params, s.dt) for s in specs]
    rng = np.random.default_rng(3)
    n = len(specs)
    out = np.empty((4, n))
    status = np.zeros(n, dtype=np.int8)
    for k in range(400):
        t = k * 1e-3
        # positions near the references, velocities across the sat band and beyond
        x = rng.normal(0.0, 0.05, n)
        v = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-6, -1, n)
        batch.tick(t, x, v, status, out)
        for j, (s, law) in enumerate(zip(specs, laws, strict=True)):
            ref = s.reference.sample(t)
            u = law.step(float(x[j]), float(v[j]), ref)
            assert out[0, j] == u, (j, s.controller, k)
            assert (out[1, j], out[2, j], out[3, j]) == (ref.xd, ref.vd,
                                                         s.reference.nominal(t).xd)
            for name, value in law.telemetry().items():
                assert batch.telemetry(name)[j] == value, (name, j, k)


def test_what_the_kernel_does_not_take_is_named() -> None:
    ref = Reference(task("ramp"))
    assert unbatched_reason("adaptive", ref) is None
    assert "no batched kernel" in (unbatched_reason("magic", ref) or "")
    many = Reference(task("ramp"), PersistentExcitation(
        tuple(Tone(0.001, 1.0 + i) for i in range(MAX_TONES + 1))))
    assert "at most" in (unbatched_reason("pid", many) or "")
    with pytest.raises(ValueError, match="at most"):
        LawBatch([LawSpec("pid", ControllerParams(), 1e-3, many)])
