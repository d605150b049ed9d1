"""The fixed-point compensator step on integers: the line-by-line mirror of firmware_ref/fc.c.

Same control law and discretisation as `controller.law.adaptive.AdaptiveCompensator`
(eq. 2.17, 3.2, 3.5, 3.10; forward Euler, theta_k used in the command, then updated):

    e      = [ I_k, xd - x, vd - v ],  I_k = I_{k-1} + dt (xd - x)
    uL     = ad + kd (vd - v) + kp (xd - x) + ki I_k                     (eq. 2.17)
    w      = [ v, sat(v), sat(v) exp(-(v/v0)^2) ],  F_hat = theta_k . w   (eq. 3.4, 3.5)
    s      = pb . e,  pb = b_e^T P,  A^T P + P A = -Q                    (eq. 3.10)
    theta_{k+1} = theta_k + dt Gamma (w s - sigma_mod (theta_k - theta0)) [projection]
    u      = clamp(uL + F_hat, force_limit)

in the integer formats of `controller.fixed.qformat` (every word, shift and limit is named
there). The step receives the *nominal* reference and adds the p.e. itself (phase
accumulators + sine table), as drive firmware would.

`FcParams`, `FcState`, `FcInput`, `FcOutput` are the C structs: each field declares its
format role and length (`word`), and ``firmware_ref/gen_header.py`` writes the C structs
from these declarations, `controller.fixed.c_step` the ctypes ones, so the layout exists
once. `fc_init`, `fc_step`, `fc_pe_reference`, `fc_sin_q30`, `fc_exp_q30` read as fc.c
does, name for name and line for line; nothing here is for experiments (the word-length
sweep's hooks are in `controller.fixed.compensator`).
"""

from __future__ import annotations

from dataclasses import Field, astuple, dataclass, field, fields
from typing import Any

from controller.fixed.qformat import (
    ACC_MAX,
    ACC_MIN,
    ACC_USE_SHIFT,
    EXP_FRAC_BITS,
    EXP_LIMIT,
    EXP_MASK,
    FC_MAX_TONES,
    FUNIT,
    INT32_MAX,
    ONE,
    QUARTER_TURN,
    SH_AD,
    SH_DTH,
    SH_FHAT_V,
    SH_FHAT_W,
    SH_GAIN_I,
    SH_GAIN_X,
    SH_INTEG,
    SH_LEAK,
    SH_OUT,
    SH_PE,
    SH_R,
    SH_S,
    SH_S_I,
    SH_S_X,
    SH_SAT,
    SH_WS_V,
    SH_WS_W,
    SIN_FRAC_BITS,
    SIN_MASK,
    UINT32_MASK,
    asl,
    clamp,
    generate_tables,
    mul_q,
    rshift_round,
    sat_s32,
)

TABLES = generate_tables()
_SIN = TABLES.sine
_EXP = TABLES.exp
TONES = "FC_MAX_TONES"  # the length of the p.e. arrays, by the name C gives it


def word(role: str | None, doc: str, n: int | str = 1) -> Any:
    """A struct member: format role (`qformat.FORMATS` key; None: a plain int32 flag or
    count), `n` words (an array if n > 1; `TONES` for one word per p.e. tone), and its
    comment in the C header."""
    return field(metadata={"role": role, "n": n, "doc": doc})


def member(f: Field[Any]) -> tuple[str | None, int, str]:
    """(role, length, doc) of a struct member declared with `word`."""
    n = f.metadata["n"]
    return f.metadata["role"], FC_MAX_TONES if n == TONES else n, f.metadata["doc"]


def member_dim(f: Field[Any]) -> str:
    """The array length of a member as the C header writes it ('' for a scalar)."""
    n = f.metadata["n"]
    return f"[{n}]" if n == TONES or n > 1 else ""


# --------------------------------------------------------------------------- structs


@dataclass(frozen=True, slots=True)
class FcParams:
    """fc_params_t: every parameter as the integer the C step is given (field order =
    struct order = vector-file order); made once from floats by
    `controller.fixed.compensator.fixed_params`."""

    theta0: tuple[int, int, int] = word("ACC", "initial estimates [b, alpha0, alpha1]", 3)
    theta_lo: int = word("ACC", "projection box (used if projection != 0)")
    theta_hi: int = word("ACC", "projection box upper bound")
    kp: int = word("GAIN", "PID gain kp")
    kd: int = word("GAIN", "PID gain kd")
    ki: int = word("GAIN", "PID gain ki")
    pb: tuple[int, int, int] = word("PB", "b_e^T P", 3)
    dt: int = word("DT", "period [s]")
    dtg: tuple[int, int, int] = word("DTG", "dt gamma_i", 3)
    dtgs: tuple[int, int, int] = word("DTGS", "dt gamma_i sigma_mod", 3)
    dead_zone: int = word("S", "dead zone on |s|")
    inv_v0: int = word("INV", "1 / v0 [s/m]")
    inv_vc: int = word("INV", "1 / vc [s/m]")
    force_limit: int = word("F", "force limit [N]")
    projection: int = word(None, "0 / 1")
    n_tones: int = word(None, "p.e. tones, 0 .. FC_MAX_TONES (clamped)")
    pe_amp_x: tuple[int, int, int, int] = word("X", "p.e. A", TONES)
    pe_amp_v: tuple[int, int, int, int] = word("X", "p.e. A w", TONES)
    pe_amp_a: tuple[int, int, int, int] = word("X", "p.e. A w^2", TONES)
    pe_inc: tuple[int, int, int, int] = word("PHASE", "p.e. phase increment per step", TONES)
    pe_phase0: tuple[int, int, int, int] = word("PHASE", "p.e. initial phase", TONES)


@dataclass(frozen=True, slots=True)
class FcState:
    """fc_state_t: error integral, theta_hat and the p.e. phases."""

    integ: int = word("ACC", "error integral [m s]")
    theta: tuple[int, int, int] = word("ACC", "theta_hat [b, alpha0, alpha1]", 3)
    phase: tuple[int, int, int, int] = word("PHASE", "p.e. phases (wrap by design)", TONES)


@dataclass(frozen=True, slots=True)
class FcInput:
    """fc_input_t: measurement (FEEDBACK words, sign-extended) and nominal reference."""

    x: int = word("X", "position [m]")
    v: int = word("X", "velocity [m/s]")
    xd: int = word("X", "nominal reference xd (p.e. is added by the step)")
    vd: int = word("X", "nominal reference vd")
    ad: int = word("X", "nominal reference ad")


@dataclass(frozen=True, slots=True)
class FcOutput:
    """fc_output_t: force command and F_hat (FORCE_CMD.Force, CTRL_TELEMETRY.FHat), s."""

    force: int = word("F", "force command [N]")
    f_hat: int = word("F", "friction estimate F_hat [N]")
    s: int = word("S", "b_e^T P e")


STRUCTS: dict[str, type] = {"params": FcParams, "state": FcState, "input": FcInput,
                            "output": FcOutput}


def flatten(obj: FcParams | FcState | FcInput | FcOutput) -> list[int]:
    """Words of a struct in C member order (arrays expanded)."""
    out: list[int] = []
    for value in astuple(obj):
        out.extend(value if isinstance(value, tuple) else (value,))
    return out


def unflatten(cls: type, words: list[int]) -> Any:
    """Inverse of `flatten` for FcParams / FcState / FcInput / FcOutput."""
    if len(words) != word_count(cls):
        raise ValueError(f"{cls.__name__}: {len(words)} words, expected {word_count(cls)}")
    it = iter(words)
    values: list[object] = []
    for f in fields(cls):
        _, n, _ = member(f)
        values.append(tuple(next(it) for _ in range(n)) if n > 1 else next(it))
    return cls(*values)


def word_count(cls: type) -> int:
    """Words of a struct in a vector-file row."""
    return sum(member(f)[1] for f in fields(cls))


# --------------------------------------------------------------------------- the step


def fc_sin_q30(phase: int) -> int:
    """sin(2 pi phase / 2^32) in Q1.30: quarter-wave table, linear interpolation."""
    quad = phase >> 30
    off = phase & (QUARTER_TURN - 1)
    if quad & 1:
        off = QUARTER_TURN - off
    idx = off >> SIN_FRAC_BITS
    y0 = _SIN[idx]
    y = y0 + rshift_round((_SIN[idx + 1] - y0) * (off & SIN_MASK), SIN_FRAC_BITS)
    return -y if quad & 2 else y


def fc_exp_q30(v: int, inv_v0: int) -> int:
    """exp(-(v/v0)^2) in Q1.30 from v (X) and 1/v0 (INV): table in r = |v|/v0 (R)."""
    av = abs(v)
    r = rshift_round(av * inv_v0, SH_R)
    if r < 0 or r >= EXP_LIMIT:
        return 0
    idx = r >> EXP_FRAC_BITS
    y0 = _EXP[idx]
    return y0 + rshift_round((_EXP[idx + 1] - y0) * (r & EXP_MASK), EXP_FRAC_BITS)


def fc_pe_reference(p: FcParams, phase: list[int], xd: int, vd: int, ad: int
                    ) -> tuple[int, int, int]:
    """Nominal reference + p.e. tones (eq. 3.3 ff: sinusoids added to xd and its
    derivatives), saturated to X words; advances `phase` (in place) by one step."""
    n = 0 if p.n_tones < 0 else FC_MAX_TONES if p.n_tones > FC_MAX_TONES else p.n_tones
    for j in range(n):  # |sum| < 2^31 (1 + FC_MAX_TONES)
        ph = phase[j]
        sn = fc_sin_q30(ph)
        cs = fc_sin_q30((ph + QUARTER_TURN) & UINT32_MASK)
        xd += mul_q(p.pe_amp_x[j], sn, SH_PE)
        vd += mul_q(p.pe_amp_v[j], cs, SH_PE)
        ad -= mul_q(p.pe_amp_a[j], sn, SH_PE)
        phase[j] = (ph + p.pe_inc[j]) & UINT32_MASK  # unsigned: wraps modulo one turn
    return sat_s32(xd), sat_s32(vd), sat_s32(ad)


def fc_init(p: FcParams) -> FcState:
    """fc_init: integral 0, theta = theta0 (clamped), phases = their initial values."""
    integ = 0
    theta = tuple(clamp(p.theta0[i], ACC_MIN, ACC_MAX) for i in range(3))
    phase = tuple(p.pe_phase0[i] for i in range(FC_MAX_TONES))
    return FcState(integ, theta, phase)  # type: ignore[arg-type]


def fc_step(p: FcParams, s: FcState, inp: FcInput) -> tuple[FcState, FcOutput]:
    """fc_step: one control period on integers (returns the new state and the output)."""
    phase = list(s.phase)

    # state words into range: a corrupted state cannot overflow anything below
    integ = clamp(s.integ, ACC_MIN, ACC_MAX)
    th = [clamp(s.theta[i], ACC_MIN, ACC_MAX) for i in range(3)]

    # reference + p.e.
    xd, vd, ad = fc_pe_reference(p, phase, inp.xd, inp.vd, inp.ad)
    ex = sat_s32(xd - inp.x)
    ev = sat_s32(vd - inp.v)

    # error integral: |integ| <= 2^47, |dt ex| <= 2^50
    integ = clamp(integ + mul_q(p.dt, ex, SH_INTEG), ACC_MIN, ACC_MAX)
    i_use = sat_s32(rshift_round(integ, ACC_USE_SHIFT))

    # uL (eq. 2.17), Q31.32: terms <= 2^42, 2^54, 2^54, 2^51
    u_lin = (asl(ad, SH_AD) + mul_q(p.kd, ev, SH_GAIN_X)
             + mul_q(p.kp, ex, SH_GAIN_X) + mul_q(p.ki, i_use, SH_GAIN_I))

    # regression vector (eq. 3.4)
    w1 = clamp(mul_q(inp.v, p.inv_vc, SH_SAT), -ONE, ONE)
    w2 = mul_q(w1, fc_exp_q30(inp.v, p.inv_v0), FUNIT.frac_bits)

    # F_hat = theta_k . w (eq. 3.5), Q31.32: terms <= 2^49, 2^39, 2^39
    t_use = [sat_s32(rshift_round(th[i], ACC_USE_SHIFT)) for i in range(3)]
    f_hat = (mul_q(t_use[0], inp.v, SH_FHAT_V) + mul_q(t_use[1], w1, SH_FHAT_W)
             + mul_q(t_use[2], w2, SH_FHAT_W))

    # s = b_e^T P e (eq. 3.10), Q.40: terms <= 2^55, 2^58, 2^58
    s64 = (mul_q(p.pb[0], i_use, SH_S_I) + mul_q(p.pb[1], ex, SH_S_X)
           + mul_q(p.pb[2], ev, SH_S_X))
    sv = sat_s32(rshift_round(s64, SH_S))
    abs_s = abs(sv)
    sa = 0 if abs_s <= p.dead_zone else sv

    # adaptive law (eq. 3.10), forward Euler, leakage, projection: |th| <= 2^47,
    # |dtg ws| <= 2^48, |dtgs dth0| <= 2^47
    ws = [sat_s32(mul_q(inp.v, sa, SH_WS_V)), sat_s32(mul_q(w1, sa, SH_WS_W)),
          sat_s32(mul_q(w2, sa, SH_WS_W))]
    nxt = [0, 0, 0]
    for i in range(3):
        t0 = clamp(p.theta0[i], ACC_MIN, ACC_MAX)
        dth0 = sat_s32(rshift_round(th[i] - t0, ACC_USE_SHIFT))
        d = mul_q(p.dtg[i], ws[i], SH_DTH) - mul_q(p.dtgs[i], dth0, SH_LEAK)
        t = th[i] + d
        if p.projection != 0:
            t = clamp(t, p.theta_lo, p.theta_hi)
        nxt[i] = clamp(t, ACC_MIN, ACC_MAX)

    # command: one rounding to Q15.16, symmetric limit
    lim = clamp(p.force_limit, 0, INT32_MAX)
    u = clamp(rshift_round(u_lin + f_hat, SH_OUT), -lim, lim)
    out = FcOutput(u, sat_s32(rshift_round(f_hat, SH_OUT)), sv)

    state = FcState(integ, (nxt[0], nxt[1], nxt[2]), tuple(phase))  # type: ignore[arg-type]
    return state, out
