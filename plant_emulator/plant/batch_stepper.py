"""N plants advanced together over one control period (ZOH), for batched closed loops.

Every plant has its own parameters (`PlantParams`, any variant of chapter 5.3), state and
step-size proposal h, and the compiled loop (`_lugre_batch.c`) runs for each the same
ROS3P code as `stepper.Plant` (the one text `ros3p.h`, eight lanes wide here, one there)
with its own error control: plant j after `advance` is bit for bit what `Plant.advance`
gives for it alone. A plant whose integration diverges is marked in `status` and left as
it is; the others go on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from plant_emulator.plant import _lugre_batch
from plant_emulator.plant.layout import STATE_NAMES
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import StepperTolerances, packed_params

#: Rows of `PlantBatch.state` (`layout.STATE_ROWS`).
STATE_ROWS = STATE_NAMES


class PlantBatch:
    """N plants: `state` is a (5, N) array with rows x, v, z, ua and h (see STATE_ROWS)."""

    def __init__(self, params: Sequence[PlantParams],
                 tolerances: StepperTolerances | None = None) -> None:
        self.params = list(params)
        self.n = n = len(self.params)
        self.packed = np.array([packed_params(p, tolerances) for p in self.params],
                               dtype=np.float64).reshape(n, -1)
        self.state = np.zeros((len(STATE_ROWS), n))
        self.steps = np.zeros(n, dtype=np.int64)  # accepted internal steps, per plant
        self.rejected = np.zeros(n, dtype=np.int64)
        self.status = np.zeros(n, dtype=np.int8)  # 0 running, 1 diverged

    @property
    def x(self) -> np.ndarray:
        return self.state[0]

    @property
    def v(self) -> np.ndarray:
        return self.state[1]

    @property
    def z(self) -> np.ndarray:
        return self.state[2]

    def advance(self, force: np.ndarray, t: float, dt: float) -> int:
        """Advance every running plant from time t over dt with its force held (ZOH);
        returns how many diverged in this period (their `status` becomes 1)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if force.dtype != np.float64 or force.shape != (self.n,) \
                or not force.flags.c_contiguous:
            raise ValueError(f"force must be a contiguous float64 array of {self.n}")
        return _lugre_batch.advance_batch(self.n, self.packed, self.state, force, t, dt,
                                          self.steps, self.rejected, self.status)

    def friction(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """Friction force F = sigma0 z + sigma1 dz/dt + b v of every plant at time t
        (eq. 2.4, the operations of `friction.friction_force`)."""
        out = np.empty(self.n) if out is None else out
        _lugre_batch.friction_batch(self.n, self.packed, self.state, t, out)
        return out
