"""The loop designed for an identified axis: PID gains, the compensator's
initial estimates, adaptation gains and p.e., from an `Identification`.

- PID (eq. 2.17, feed-forward m xd'' with controller.mass = m): the thesis' gains place
  the closed-loop poles of s^3 + kd s^2 + kp s + ki
  for a unit mass; for mass m the characteristic polynomial is m s^3 + kd s^2 + kp s + ki,
  so kp = 3 m, kd = 6 m, ki = 4 m keep the same poles.
- Static estimates (eq. 2.18): b_hat, alpha0_hat, alpha1_hat, v0 as fitted; vc and
  sigma0_hat / sigma1_hat from pre-sliding where it ran (else the thesis' vc = v0 / 10).
- Adaptation (eq. 3.10): for mass m the estimate error enters the error dynamics over m,
  so s = (b_e / m)^T P e (controller/law/lyapunov.py). gamma = 10 m kappa, kappa the
  axis' breakaway over the thesis' ((alpha0 + alpha1) / 1.5 N), moves each estimate by
  the same fraction of the axis' friction per unit of tracking error as the thesis'
  Gamma = 10 I does (theta_hat' / kappa = (gamma / (m kappa)) w b_e^T P e). For the
  thesis' plant with every force scaled by m (m, alpha0, alpha1, b, sigma0, sigma1),
  kappa = m, and these gains give the thesis' x(t) to rounding (u = m u_thesis).
- p.e.: the thesis' 2 Hz tone; its amplitude the smallest of AMPLITUDES whose p.e. level
  of w(v) along task 1 (definition 3.3.1, Gram form, `controller.analysis.pe`) with the
  identified v0 and vc reaches the level the thesis' 1 cm tone has on the thesis' plant;
  the section 4.6 bounds (`section_4_6_report`) for the identified friction are reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.analysis.identify_fit import Identification
from controller.analysis.pe import (
    disturbance_bounds,
    gram_levels,
    lyapunov_margins,
    max_pe_level,
    required_pe_level,
    v_prime_max,
)
from controller.law.lyapunov import design
from controller.law.params import ControllerParams
from controller.law.reference import PersistentExcitation, Reference, Tone, task
from plant_emulator.plant.params import PlantParams

THESIS = ControllerParams()
THESIS_PLANT = PlantParams()
PE_HZ = 2.0
THESIS_PE = Tone(0.01, PE_HZ)
AMPLITUDES = (0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.04)


@dataclass(frozen=True)
class Design:
    """What `run --config` needs: controller parameters, p.e., and how it was chosen."""

    params: dict[str, float]  # ControllerParams fields
    pe: Tone
    pe_level: float
    pe_level_thesis: float
    section_4_6: dict[str, object]

    def controller_params(self) -> ControllerParams:
        return ControllerParams(**self.params)  # type: ignore[arg-type]


def identified_plant(r: Identification, base: PlantParams | None = None) -> PlantParams:
    """The identified axis as plant parameters (what `hil --set plant....` emulates)."""
    st = r.stribeck
    base = base or PlantParams()
    if st is None or r.mass is None:
        raise ValueError("the axis is not identified (no Stribeck fit or no mass)")
    changes: dict[str, object] = {"m": r.mass.value, "alpha0": st.alpha0.value,
                                  "alpha1": st.alpha1.value, "v0": st.v0.value,
                                  "b": st.b.value, "stribeck": st.shape}
    if r.sigma0 is not None and r.sigma1 is not None and r.vc is not None:
        changes.update(sigma0=r.sigma0.value, sigma1=r.sigma1.value, vc=r.vc.value)
    else:
        changes["vc"] = st.v0.value / 10.0
    return base.with_(**changes)


def pe_level(plant: PlantParams, tone: Tone, duration: float = 20.0) -> float:
    """Minimum Gram p.e. level of w(v) (1 s windows) along task 1 with `tone`."""
    ref = Reference(task("ramp"), PersistentExcitation((tone,)))
    t = np.arange(0.0, duration, 1e-3)
    v = np.array([ref.sample(float(x)).vd for x in t])
    return float(np.min(gram_levels(t, v, 1.0, plant.v0, plant.vc).levels))


def friction_scale(plant: PlantParams) -> float:
    """kappa: the axis' breakaway force alpha0 + alpha1 over the thesis' plant's."""
    return (plant.alpha0 + plant.alpha1) / (THESIS_PLANT.alpha0 + THESIS_PLANT.alpha1)


def loop_params(plant: PlantParams) -> dict[str, float]:
    """The ControllerParams fields of the loop for `plant` (the module docstring's rules)."""
    m = plant.m
    return {
        "kp": THESIS.kp * m, "kd": THESIS.kd * m, "ki": THESIS.ki * m, "mass": m,
        "b_hat": plant.b, "alpha0_hat": plant.alpha0, "alpha1_hat": plant.alpha1,
        "v0": plant.v0, "vc": plant.vc, "gamma": THESIS.gamma * m * friction_scale(plant),
        "sigma0_hat": plant.sigma0, "sigma1_hat": plant.sigma1,
    }


def design_for(r: Identification) -> Design:
    """The loop for the identified axis (see the module docstring)."""
    plant = identified_plant(r)
    params = loop_params(plant)
    target = pe_level(THESIS_PLANT, THESIS_PE)
    tone, level = THESIS_PE, -math.inf
    for a in AMPLITUDES:
        tone = Tone(a, PE_HZ)
        level = pe_level(plant, tone)
        if level >= target:
            break
    cp = ControllerParams(**params)  # type: ignore[arg-type]
    return Design(params, tone, level, target, section_4_6_bounds(cp, plant, tone))


def section_4_6_bounds(cp: ControllerParams, plant: PlantParams, tone: Tone
                       ) -> dict[str, object]:
    """The a-priori bounds of theorem 4.6.1 for the identified friction (appendix B,
    condition (i), step 1's eps0), without the Q search of `section_4_6_report`."""
    b = disturbance_bounds(plant.alpha0, plant.alpha1, plant.sigma0, plant.sigma1, plant.vc)
    b_max = 1.0 / cp.mass  # the estimate error enters the error dynamics over m
    mg = lyapunov_margins(design(cp.kp, cp.kd, cp.ki, cp.q_diag, cp.mass), b.d_max, b_max)
    v_max = 0.02 + tone.amplitude * 2 * math.pi * tone.hz
    eps_req = required_pe_level(mg.gamma_prime, v_prime_max(b, v_max, b_max))
    return {"nu_max_n": b.nu_max, "d_max_n_s_per_m": b.d_max,
            "condition_i": mg.condition_i, "lambda_q_prime": mg.lambda_q_prime,
            "eps0_required": eps_req, "eps0_max_possible": max_pe_level(v_max),
            "feasible": bool(mg.condition_i and eps_req < max_pe_level(v_max))}
