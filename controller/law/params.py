"""Controller parameters: the one place for gains and model knowledge (thesis chapters 2.3, 3)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class ControllerParams:
    """Every knob of the compensators; each controller uses the subset it needs.

    PID gains (eq. 2.17): kp, kd, ki; mass [kg] multiplies the acceleration feed-forward
    (the thesis' unit mass: 1; an identified axis: its mass). Nominal friction
    knowledge (eq. 2.18): b_hat, alpha0_hat, alpha1_hat, with the Stribeck velocity v0
    and saturation width vc.
    detune scales b_hat, alpha0_hat, alpha1_hat by (1 + detune) (chapter 2.3.2: -0.1, +0.5).
    force_limit clamps the command symmetrically [N].

    Adaptive compensator (eq. 3.10, `controller.law.adaptive`):
      gamma, gamma_b, gamma_a0, gamma_a1: Gamma = gamma * diag(gamma_b, gamma_a0, gamma_a1).
      q1, q2, q3: Q = diag(q1, q2, q3) of the Lyapunov equation A^T P + P A = -Q.
      theta0_scale: initial estimates = theta0_scale * [b_hat, alpha0_hat, alpha1_hat]
        (1.5 = "+50 %" of chapter 5.2; `detune` is the static compensator's knob only).
      Robust modifications (chapter 3.3.1 mentions them; all off by default):
        projection with box [theta_min, theta_max] on every component, sigma_mod (leakage
        towards the initial estimate, 0 = off), dead_zone on |b_e^T P e| (0 = off).
    Observer compensator (chapter 2.3.2, `controller.law.observer`): observer_k, and
      observer_scale multiplying all five friction parameters b_hat, alpha0_hat,
      alpha1_hat, sigma0_hat, sigma1_hat (1.5 = the thesis' +50 %).

    Every field is a plain scalar so a CLI can override it with NAME=VALUE.
    """

    kp: float = 3.0
    kd: float = 6.0
    ki: float = 4.0
    mass: float = 1.0
    b_hat: float = 0.4
    alpha0_hat: float = 1.0
    alpha1_hat: float = 0.5
    v0: float = 1e-3
    vc: float = 1e-4
    detune: float = 0.0
    force_limit: float = 1e3
    # adaptive law (eq. 3.10); default gains justified in controller/adaptive.py
    gamma: float = 10.0
    gamma_b: float = 1.0
    gamma_a0: float = 1.0
    gamma_a1: float = 1.0
    q1: float = 1.0
    q2: float = 1.0
    q3: float = 1.0
    theta0_scale: float = 1.0
    projection: bool = False
    theta_min: float = 0.0
    theta_max: float = 10.0
    sigma_mod: float = 0.0
    dead_zone: float = 0.0
    # internal-state observer (eq. 2.20)
    observer_k: float = 10.0
    observer_scale: float = 1.5
    sigma0_hat: float = 1e5
    sigma1_hat: float = math.sqrt(1e5)

    def __post_init__(self) -> None:
        if not isinstance(self.projection, bool):
            raise ValueError(f"controller.projection must be a bool, got {self.projection!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"controller.{f.name} must be finite, got {value!r}")
        non_negative = ("kp", "kd", "ki", "b_hat", "alpha0_hat", "alpha1_hat", "gamma",
                        "gamma_b", "gamma_a0", "gamma_a1", "theta0_scale", "sigma_mod",
                        "dead_zone", "observer_k", "sigma1_hat")
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"controller.{name} must be >= 0, got {getattr(self, name)!r}")
        positive = ("mass", "v0", "vc", "force_limit", "q1", "q2", "q3", "observer_scale",
                    "sigma0_hat")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"controller.{name} must be > 0, got {getattr(self, name)!r}")
        if self.detune <= -1.0:
            raise ValueError(f"controller.detune must be > -1, got {self.detune!r}")
        if not self.theta_min < self.theta_max:
            raise ValueError(f"controller.theta_min ({self.theta_min!r}) must be < "
                             f"theta_max ({self.theta_max!r})")

    @property
    def theta_nominal(self) -> tuple[float, float, float]:
        """[b, alpha0, alpha1] as the controller believes them, detuning applied."""
        k = 1.0 + self.detune
        return (k * self.b_hat, k * self.alpha0_hat, k * self.alpha1_hat)

    @property
    def theta0(self) -> tuple[float, float, float]:
        """Initial estimates of the adaptive law: theta0_scale * [b, alpha0, alpha1]."""
        k = self.theta0_scale
        return (k * self.b_hat, k * self.alpha0_hat, k * self.alpha1_hat)

    @property
    def gamma_diag(self) -> tuple[float, float, float]:
        """Diagonal of the adaptation gain Gamma."""
        g = self.gamma
        return (g * self.gamma_b, g * self.gamma_a0, g * self.gamma_a1)

    @property
    def q_diag(self) -> tuple[float, float, float]:
        """Diagonal of the Lyapunov weight Q."""
        return (self.q1, self.q2, self.q3)

