"""The fixed-point step behind the Controller protocol: float parameters converted once,
float measurements quantised at the boundary, the Q15.16 force converted back.

`fixed_params` turns ControllerParams (floats) into the `FcParams` words once at init (the
C side is handed the same integers; it never sees a float). `FixedAdaptiveCompensator`
runs `controller.fixed.step.fc_step`; give the float reference
``Reference(task, PersistentExcitation(tones))`` and this compensator ``Reference(task)``
plus ``pe=tones`` to compare them (the step adds its p.e. itself).

Word-length sweep (``friction-hil compare --sweep``): `theta_frac` < 40 models a theta_hat
register with that many fraction bits (theta rounded to that grid after each step, and
theta0 at init); `vel_frac` < 21 a velocity word with fewer fraction bits. Both act on the
step's inputs and state from outside, so the mirror of fc.c stays exactly fc.c.
"""

from __future__ import annotations

import math

from controller.fixed.qformat import (
    ACC_MAX,
    ACC_MIN,
    FACC,
    FC_MAX_TONES,
    FDT,
    FDTG,
    FDTGS,
    FF,
    FGAIN,
    FINV,
    FPB,
    FS,
    FUSE,
    FX,
    INT32_MAX,
    UINT32_MASK,
    QFormat,
    asl,
    clamp,
    round_half_away,
    rshift_round,
    sat_s32,
)
from controller.fixed.step import FcInput, FcOutput, FcParams, FcState, fc_init, fc_step
from controller.law.base import RefSample
from controller.law.lyapunov import pb_row
from controller.law.params import ControllerParams
from controller.law.reference import Tone

# --------------------------------------------------------------------------- conversion


def _checked(fmt: QFormat, value: float, name: str) -> int:
    raw = round_half_away(math.ldexp(value, fmt.frac_bits))
    if not fmt.raw_min <= raw <= fmt.raw_max:
        raise ValueError(f"{name} = {value!r} does not fit {fmt.name} "
                         f"([{fmt.minimum:g}, {fmt.maximum:g}]); see controller.fixed.qformat")
    return raw


def _pad(values: list[int]) -> tuple[int, int, int, int]:
    v = [*values, *([0] * (FC_MAX_TONES - len(values)))]
    return (v[0], v[1], v[2], v[3])


def _theta0_word(value: float) -> int:
    _checked(FUSE, value, "theta0")  # the use word's range, +-128
    return FACC.to_raw(value)


def phase_word(turns: float) -> int:
    """A phase in turns as U0.32 (modulo one turn)."""
    return round_half_away(math.ldexp(turns, 32)) & UINT32_MASK


def fixed_params(params: ControllerParams | None = None, dt: float = 1e-3,
                 pe: tuple[Tone, ...] = ()) -> FcParams:
    """FcParams from float parameters, once at init (values read from `params` at run
    time; pb from the Lyapunov solve). Raises ValueError if a value does not fit."""
    p = params or ControllerParams()
    if len(pe) > FC_MAX_TONES:
        raise ValueError(f"at most {FC_MAX_TONES} p.e. tones, got {len(pe)}")
    pb = pb_row(p.kp, p.kd, p.ki, p.q_diag)
    gam = p.gamma_diag
    amp_x, amp_v, amp_a, inc, ph0 = [], [], [], [], []
    for j, tone in enumerate(pe):
        if not tone.hz * dt < 0.5:
            raise ValueError(f"p.e. tone {j}: {tone.hz} Hz is above the Nyquist rate of dt")
        w = 2.0 * math.pi * tone.hz
        amp_x.append(_checked(FX, tone.amplitude, f"pe[{j}] amplitude"))
        amp_v.append(_checked(FX, tone.amplitude * w, f"pe[{j}] amplitude*w"))
        amp_a.append(_checked(FX, tone.amplitude * w * w, f"pe[{j}] amplitude*w^2"))
        inc.append(phase_word(tone.hz * dt))
        ph0.append(phase_word(tone.phase / (2.0 * math.pi)))
    return FcParams(
        theta0=tuple(_theta0_word(t) for t in p.theta0),  # type: ignore[arg-type]
        theta_lo=clamp(FACC.to_raw(p.theta_min), ACC_MIN, ACC_MAX),
        theta_hi=clamp(FACC.to_raw(p.theta_max), ACC_MIN, ACC_MAX),
        kp=_checked(FGAIN, p.kp, "kp"), kd=_checked(FGAIN, p.kd, "kd"),
        ki=_checked(FGAIN, p.ki, "ki"),
        pb=tuple(_checked(FPB, x, "pb") for x in pb),  # type: ignore[arg-type]
        dt=_checked(FDT, dt, "dt"),
        dtg=tuple(_checked(FDTG, dt * g, "dt*gamma") for g in gam),  # type: ignore[arg-type]
        dtgs=tuple(_checked(FDTGS, dt * g * p.sigma_mod, "dt*gamma*sigma_mod")  # type: ignore[arg-type]
                   for g in gam),
        dead_zone=_checked(FS, p.dead_zone, "dead_zone"),
        inv_v0=_checked(FINV, 1.0 / p.v0, "1/v0"), inv_vc=_checked(FINV, 1.0 / p.vc, "1/vc"),
        force_limit=min(FF.to_raw(p.force_limit), INT32_MAX),  # the wire's range at most
        projection=int(p.projection), n_tones=len(pe),
        pe_amp_x=_pad(amp_x), pe_amp_v=_pad(amp_v), pe_amp_a=_pad(amp_a),
        pe_inc=_pad(inc), pe_phase0=_pad(ph0),
    )


def quantize_velocity(v: float, vel_frac: int = FX.frac_bits) -> int:
    """v as an X word carrying only `vel_frac` fraction bits (21 = the wire's)."""
    q = round_half_away(math.ldexp(v, vel_frac))
    return sat_s32(asl(clamp(q, -(1 << 62), 1 << 62), FX.frac_bits - vel_frac))


def quantize_input(x: float, v: float, ref: RefSample, vel_frac: int = FX.frac_bits
                   ) -> FcInput:
    """Float measurement and nominal reference -> the step's input words."""
    return FcInput(FX.to_raw(x), quantize_velocity(v, vel_frac), FX.to_raw(ref.xd),
                   FX.to_raw(ref.vd), FX.to_raw(ref.ad))


def round_theta(state: FcState, theta_frac: int) -> FcState:
    """The state with theta_hat rounded to `theta_frac` fraction bits (sweep hook)."""
    g = FACC.frac_bits - theta_frac
    if g <= 0:
        return state
    theta = tuple(clamp(asl(rshift_round(t, g), g), ACC_MIN, ACC_MAX) for t in state.theta)
    return FcState(state.integ, theta, state.phase)  # type: ignore[arg-type]


def telemetry_of(state: FcState, out: FcOutput) -> dict[str, float]:
    """The float reference's telemetry keys from the step's words: theta_{k+1}, F_hat and
    s of this tick, error integral."""
    b, a0, a1 = (FACC.to_float(t) for t in state.theta)
    return {"b_hat": b, "alpha0_hat": a0, "alpha1_hat": a1, "f_hat": FF.to_float(out.f_hat),
            "s": FS.to_float(out.s), "integral": FACC.to_float(state.integ)}


class FixedAdaptiveCompensator:
    """The fixed-point step behind the Controller protocol (float at the boundary).

    `pe` tones are generated inside the step: pass the nominal reference to `step`.
    `theta_frac` / `vel_frac` below their defaults (40 / 21) are for the word-length sweep
    only; the C step has the defaults.
    """

    name = "adaptive_fixed"
    generates_pe = True  # the step adds its p.e. tones to the nominal reference

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3,
                 pe: tuple[Tone, ...] = (), *, theta_frac: int = FACC.frac_bits,
                 vel_frac: int = FX.frac_bits) -> None:
        if not 0 < theta_frac <= FACC.frac_bits or not 0 < vel_frac <= FX.frac_bits:
            raise ValueError("theta_frac must be in 1..40 and vel_frac in 1..21")
        self.params = params or ControllerParams()
        if self.params.mass != 1.0:
            raise ValueError("the firmware step has the thesis' unit-mass feed-forward: "
                             f"controller.mass = {self.params.mass:g} needs arith float")
        self.dt = dt
        self.pe = tuple(pe)
        self.theta_frac = theta_frac
        self.vel_frac = vel_frac
        self.fixed = fixed_params(self.params, dt, self.pe)
        self.state = round_theta(fc_init(self.fixed), theta_frac)
        self.last_input: FcInput | None = None
        self.last_output = FcOutput(0, 0, 0)

    def reset(self) -> None:
        self.state = round_theta(fc_init(self.fixed), self.theta_frac)
        self.last_input = None
        self.last_output = FcOutput(0, 0, 0)

    def step_raw(self, inputs: FcInput) -> FcOutput:
        """fc_step on integers: advances the state, returns the output words."""
        state, out = fc_step(self.fixed, self.state, inputs)
        self.state = round_theta(state, self.theta_frac)
        self.last_input, self.last_output = inputs, out
        return out

    def step(self, x: float, v: float, ref: RefSample) -> float:
        out = self.step_raw(quantize_input(x, v, ref, self.vel_frac))
        return FF.to_float(out.force)

    def telemetry(self) -> dict[str, float]:
        """Same keys as AdaptiveCompensator: theta_{k+1}, F_hat and s of this tick."""
        return telemetry_of(self.state, self.last_output)
