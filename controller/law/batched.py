"""The float control laws over N scenarios at once, one call per control tick.

Each scenario has its own controller (pid, static, adaptive or observer: eq. 2.17, 2.18,
3.10, 2.20), parameters, period and reference (task and p.e. tones). The compiled kernel
(`_batched.c`) mirrors the Python laws of this package operation for operation, with the
same libm functions as the math module, so scenario j's force command and telemetry are
bit for bit those of its `Controller` run alone (checked by the tests for every law).
The fixed-point twin (`controller.fixed`) is not batched: a batch runs it one by one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.law import _batched
from controller.law.lyapunov import pb_row
from controller.law.params import ControllerParams
from controller.law.reference import TWO_PI, Ramp, Reference, Sine, Step

#: Controllers the kernel runs, by registry name, and their telemetry (as `telemetry()`
#: of the Python law names it, in its order).
TELEMETRY: dict[str, tuple[str, ...]] = {
    "pid": ("integral", "u_linear"),
    "static": ("integral", "u_linear", "f_hat"),
    "adaptive": ("b_hat", "alpha0_hat", "alpha1_hat", "f_hat", "s", "integral"),
    "observer": ("z_hat", "z_hat_dot", "f_hat", "integral"),
}
_LAW_CODE = {"pid": 0, "static": 1, "adaptive": 2, "observer": 3}
MAX_TONES: int = _batched.MAX_TONES
STATE_NAMES: tuple[str, ...] = _batched.STATE_NAMES
OUT_NAMES: tuple[str, ...] = _batched.OUT_NAMES  # rows of the tick's output
_P = {name: i for i, name in enumerate(_batched.PARAM_NAMES)}
_S = {name: i for i, name in enumerate(STATE_NAMES)}


def unbatched_reason(controller: str, reference: Reference) -> str | None:
    """Why this law cannot run in the kernel (None: it can)."""
    if controller not in _LAW_CODE:
        return f"controller {controller!r} has no batched kernel"
    if len(reference.pe.tones) > MAX_TONES:
        return f"{len(reference.pe.tones)} p.e. tones, the kernel takes at most {MAX_TONES}"
    if not isinstance(reference.task, Ramp | Sine | Step):
        return f"task {reference.task!r} has no batched kernel"
    return None


@dataclass(frozen=True)
class LawSpec:
    """One scenario's control law for the kernel."""

    controller: str
    params: ControllerParams
    dt: float
    reference: Reference


def pack(spec: LawSpec) -> np.ndarray:
    """The kernel's parameter row of one law (PARAM_NAMES order), values computed as the
    Python law computes them at init."""
    reason = unbatched_reason(spec.controller, spec.reference)
    if reason is not None:
        raise ValueError(reason)
    p = spec.params
    if p.mass != 1.0:
        raise ValueError("the batched law has the thesis' unit-mass feed-forward "
                         f"(controller.mass = {p.mass:g}): run it one by one")
    row = np.zeros(_batched.NPARAMS)
    put = {"law": _LAW_CODE[spec.controller], "dt": spec.dt, "kp": p.kp, "kd": p.kd,
           "ki": p.ki, "force_limit": p.force_limit, "v0": p.v0, "vc": p.vc,
           "sigma_mod": p.sigma_mod, "dead_zone": p.dead_zone,
           "projection": float(p.projection), "theta_min": p.theta_min,
           "theta_max": p.theta_max, "observer_k": p.observer_k}
    for i, value in enumerate(p.theta_nominal):
        put[f"theta_{i}"] = value
    if spec.controller == "adaptive":
        for i, value in enumerate(pb_row(p.kp, p.kd, p.ki, p.q_diag)):
            put[f"pb_{i}"] = value
    for i, value in enumerate(p.gamma_diag):
        put[f"gamma_{i}"] = value
    for i, value in enumerate(p.theta0):
        put[f"theta0_{i}"] = value
    k = p.observer_scale  # as ObserverCompensator.__init__
    put.update(obs_b=k * p.b_hat, obs_alpha0=k * p.alpha0_hat, obs_alpha1=k * p.alpha1_hat,
               obs_sigma0=k * p.sigma0_hat, obs_sigma1=k * p.sigma1_hat)
    task = spec.reference.task
    if isinstance(task, Ramp):
        put.update(task=0, ramp_rate=task.rate)
    elif isinstance(task, Sine):
        put.update(task=1, sine_amplitude=task.amplitude, sine_omega=task.omega)
    else:
        put.update(task=2, step_height=task.height)
    tones = spec.reference.pe.tones
    put["n_tones"] = len(tones)
    for name, value in put.items():
        row[_P[name]] = value
    base = _P["tones"]
    for i, tone in enumerate(tones):  # w as PersistentExcitation.sample computes it
        row[base + 3 * i: base + 3 * i + 3] = (tone.amplitude, TWO_PI * tone.hz, tone.phase)
    return row


class LawBatch:
    """N control laws stepped together: `tick` gives every scenario's reference and force
    command at one time; `state` (N x STATE_NAMES) holds integrals, estimates, observer."""

    def __init__(self, specs: Sequence[LawSpec]) -> None:
        self.specs = list(specs)
        self.n = len(self.specs)
        self.params = np.array([pack(s) for s in self.specs]).reshape(self.n,
                                                                      _batched.NPARAMS)
        self.state = np.zeros((self.n, len(STATE_NAMES)))
        for j, s in enumerate(self.specs):
            if s.controller == "adaptive":
                self.state[j, _S["b_hat"]:_S["alpha1_hat"] + 1] = s.params.theta0

    def tick(self, t: float, x: np.ndarray, v: np.ndarray, status: np.ndarray,
             out: np.ndarray) -> None:
        """At time t from measured x, v: `out` rows (OUT_NAMES) u, xd, vd, xd_nom. A
        scenario with status != 0 (its plant diverged) gets u = 0 and keeps its state."""
        _batched.tick(self.n, self.params, self.state, t, x, v, status, out)

    def telemetry(self, name: str) -> np.ndarray:
        """One telemetry signal of every scenario (a column of `state`)."""
        return self.state[:, _S[name]]

    def estimates(self) -> np.ndarray:
        """theta_hat = [b, alpha0, alpha1] of every scenario (N x 3, a copy)."""
        return self.state[:, _S["b_hat"]:_S["alpha1_hat"] + 1].copy()
