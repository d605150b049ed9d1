"""N plants at once (plant_emulator.plant.batch_stepper): each is bit for bit its own `Plant`,
with its own step size and error control, whatever else is in the batch."""

from __future__ import annotations

import numpy as np
import pytest

from plant_emulator.plant.batch_stepper import PlantBatch
from plant_emulator.plant.friction import friction_force
from plant_emulator.plant.params import VARIANTS, PlantParams, variant
from plant_emulator.plant.stepper import Plant, PlantState


def _forces(n: int, k: int) -> np.ndarray:
    """A force per plant for period k: stick-slip, presliding and hunting levels."""
    j = np.arange(n)
    return 1.6 * np.sin(0.7 * k * 1e-3 * (1 + j)) + 0.3 * np.cos(31.0 * k * 1e-3 + j)


def test_every_variant_is_its_own_plant_bit_for_bit() -> None:
    params = [variant(name) for name in VARIANTS] * 2
    batch = PlantBatch(params)
    alone = [Plant(p) for p in params]
    states = [PlantState() for _ in params]
    for k in range(1500):
        u = _forces(len(params), k)
        t = k * 1e-3
        for j, plant in enumerate(alone):
            s = states[j]
            states[j] = plant.advance(PlantState(s.x, s.v, s.z, s.ua, t, s.h), float(u[j]),
                                      1e-3)
        batch.advance(u, t, 1e-3)
        if k % 100 == 0:
            f = batch.friction(t)
            for j, s in enumerate(states):
                assert f[j] == friction_force(params[j], s.v, s.z, t)
    for j, s in enumerate(states):
        got = batch.state[:, j]
        assert (got[0], got[1], got[2], got[3], got[4]) == (s.x, s.v, s.z, s.ua, s.h), j
        assert batch.steps[j] == alone[j].steps and batch.rejected[j] == alone[j].rejected
    assert not batch.status.any()


def test_a_stiff_member_neither_slows_nor_changes_the_others() -> None:
    """A light mass (m = 0.01: fast, stiff presliding) needs many more internal steps; the
    other plants take the steps they take alone and end in the same state."""
    calm = [PlantParams(), variant("v0_plus10"), variant("actuator_10hz")]
    stiff = PlantParams(m=0.01)
    with_stiff, without = PlantBatch([calm[0], stiff, *calm[1:]]), PlantBatch(calm)
    for k in range(800):
        u = 3.0 * (-1.0) ** (k // 2) + _forces(4, k)  # a 250 Hz square wave: slip, stick
        with_stiff.advance(u, k * 1e-3, 1e-3)
        without.advance(np.ascontiguousarray(u[[0, 2, 3]]), k * 1e-3, 1e-3)
    keep = [0, 2, 3]
    assert np.array_equal(with_stiff.state[:, keep], without.state)
    assert np.array_equal(with_stiff.steps[keep], without.steps)
    assert with_stiff.steps[1] > 3 * with_stiff.steps[0]


def test_a_diverging_member_is_marked_and_the_others_go_on() -> None:
    batch = PlantBatch([PlantParams()] * 3)
    ref = PlantBatch([PlantParams()] * 3)
    u = np.array([0.5, 1e308, -0.5])
    assert batch.advance(u, 0.0, 1e-3) == 1
    assert batch.status.tolist() == [0, 1, 0]
    ref.advance(np.array([0.5, 0.0, -0.5]), 0.0, 1e-3)
    frozen = batch.state[:, 1].copy()
    assert batch.advance(np.array([0.5, 0.0, -0.5]), 1e-3, 1e-3) == 0
    ref.advance(np.array([0.5, 0.0, -0.5]), 1e-3, 1e-3)
    assert np.array_equal(batch.state[:, [0, 2]], ref.state[:, [0, 2]])
    assert np.array_equal(batch.state[:, 1], frozen, equal_nan=True)


def test_bad_arrays_are_refused() -> None:
    batch = PlantBatch([PlantParams()] * 2)
    with pytest.raises(ValueError, match="contiguous float64"):
        batch.advance(np.zeros(3), 0.0, 1e-3)
    with pytest.raises(ValueError, match="dt must be > 0"):
        batch.advance(np.zeros(2), 0.0, 0.0)
