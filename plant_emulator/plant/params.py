"""Plant parameters: unit mass with the thesis' LuGre-type friction (thesis eq. 2.4, table p. 35).

One dataclass holds every number of the plant, including the robustness variants of
thesis chapter 5.3, so a scenario is fully described by one value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

HKind = Literal["thesis", "lugre"]
StribeckKind = Literal["gauss", "lorentz"]


@dataclass(frozen=True)
class PlantParams:
    """Unit mass with dynamic friction; defaults are the thesis' baseline values.

    h_kind:   "thesis" -> h(v) = |v| for |v| > vc else vc (eq. 2.4); "lugre" -> h(v) = |v|.
    stribeck: "gauss" -> g = alpha0 + alpha1 exp(-(v/v0)^2) (eq. 2.4);
              "lorentz" -> g = alpha0 + alpha1 / (1 + (v/v0)^2) (eq. 2.16).
    alpha1_amp, alpha1_rad_s: alpha1(t) = alpha1 + alpha1_amp cos(alpha1_rad_s t) (ch. 5.3).
    actuator_hz: first-order actuator lag with corner frequency actuator_hz; 0 disables it.
    """

    m: float = 1.0
    alpha0: float = 1.0
    alpha1: float = 0.5
    v0: float = 1e-3
    b: float = 0.4
    sigma0: float = 1e5
    sigma1: float = math.sqrt(1e5)
    vc: float = 1e-4
    h_kind: HKind = "thesis"
    stribeck: StribeckKind = "gauss"
    alpha1_amp: float = 0.0
    alpha1_rad_s: float = 0.0
    actuator_hz: float = 0.0

    def __post_init__(self) -> None:
        positive = ("m", "alpha0", "v0", "sigma0", "vc")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"plant.{name} must be finite and > 0, got {value!r}")
        for name in ("alpha1", "b", "sigma1", "alpha1_amp", "alpha1_rad_s", "actuator_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"plant.{name} must be finite and >= 0, got {value!r}")
        if self.alpha1_amp > self.alpha1 + self.alpha0:
            raise ValueError("plant.alpha1_amp must keep g(v) > 0 (alpha1_amp <= alpha0 + alpha1)")
        if self.h_kind not in ("thesis", "lugre"):
            raise ValueError(f"plant.h_kind must be 'thesis' or 'lugre', got {self.h_kind!r}")
        if self.stribeck not in ("gauss", "lorentz"):
            raise ValueError(f"plant.stribeck must be 'gauss' or 'lorentz', got {self.stribeck!r}")

    @property
    def f_static(self) -> float:
        """Static (break-away at zero force rate) friction alpha0 + alpha1."""
        return self.alpha0 + self.alpha1

    def with_(self, **changes: object) -> PlantParams:
        """Copy with fields replaced (validated)."""
        return replace(self, **changes)  # type: ignore[arg-type]


#: The thesis' robustness variants (chapter 5.3), by name.
VARIANTS: dict[str, dict[str, object]] = {
    "nominal": {},
    "lugre_h": {"h_kind": "lugre"},
    "lorentz_stribeck": {"stribeck": "lorentz"},
    "v0_plus10": {"v0": 1.1e-3},
    "alpha1_varying": {"alpha1_amp": 0.05, "alpha1_rad_s": 0.1},
    "actuator_10hz": {"actuator_hz": 10.0},
    # fig. 5-9 / 5-10: all three modelling errors of chapter 5.3 at once
    "combined_5_3": {"v0": 1.1e-3, "alpha1_amp": 0.05, "alpha1_rad_s": 0.1,
                     "actuator_hz": 10.0},
}


def variant(name: str, base: PlantParams | None = None) -> PlantParams:
    """Return the named robustness variant of `base` (default: the thesis' nominal plant)."""
    if name not in VARIANTS:
        raise KeyError(f"unknown plant variant {name!r}; known: {', '.join(VARIANTS)}")
    return replace(base or PlantParams(), **VARIANTS[name])  # type: ignore[arg-type]
