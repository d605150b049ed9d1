"""Number formats of the fixed-point compensator step: the one place they are defined.

Target: a 32-bit Cortex-M4-class MCU with a 32x32->64 multiply (SMULL/SMLAL). Every word is
int32 except the two accumulators (error integral, theta_hat) and the wide force sum, which
are int64; every product is int32 x int32 -> int64, followed by one rounding shift.

Notation Qm.n: m integer bits (sign not counted), n fraction bits, m + n + 1 = word size
(so Q15.16 is int32 with LSB 2^-16, as in the DBC); Um.n is unsigned, m + n = word size.

Arithmetic rules, mirrored by the C helpers in ``firmware_ref/fc_q.h`` (same names, ``fc_``
prefix):
  * narrowing by n bits rounds half away from zero (`rshift_round`), the same rule
    `controller.bus.own.frames.quantize` applies on the wire, so float -> raw and in-step
    narrowings round alike and the rounding error is symmetric about zero;
  * `mul_q(a, b, n)` = exact 64-bit product of two int32 words, then `rshift_round(., n)`;
  * values are clamped (`sat_s32`, `clamp`) at exactly the places the C clamps them; no
    int64 intermediate can overflow (bounds are stated where sums are formed);
  * no division and no right shift of a negative value anywhere (C's ``/`` truncates
    where Python's ``//`` floors, and C's ``>>`` of a negative value is
    implementation-defined): narrowing goes through `rshift_round`, which shifts the
    magnitude; ``<<`` of a negative value is undefined in C, hence `asl`.

`FORMATS` names every format; `Q_TABLE` documents every signal and parameter of the step
(range, resolution, reason). `generate_tables` is the single generator of the sine and
exp(-r^2) tables that the Python model uses; `SHIFTS` and the limits below are the step's
shifts and clamps. ``firmware_ref/gen_header.py`` writes all of them (and the struct
layouts of `controller.fixed.step`) into the C headers ``fc_formats.h`` and
``fc_tables.h``, so the C side types none of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1
UINT32_MASK = (1 << 32) - 1

# --------------------------------------------------------------------------- formats


@dataclass(frozen=True)
class QFormat:
    """A binary fixed-point format: `int_bits`.`frac_bits` in a `word`-bit integer."""

    int_bits: int
    frac_bits: int
    word: int = 32
    signed: bool = True

    def __post_init__(self) -> None:
        if self.int_bits + self.frac_bits + int(self.signed) != self.word:
            raise ValueError(f"{self}: int_bits + frac_bits + sign != word")

    @property
    def name(self) -> str:
        return f"{'Q' if self.signed else 'U'}{self.int_bits}.{self.frac_bits}"

    @property
    def ctype(self) -> str:
        return f"{'' if self.signed else 'u'}int{self.word}_t"

    @property
    def lsb(self) -> float:
        """Resolution 2^-frac_bits (exact as a double)."""
        return math.ldexp(1.0, -self.frac_bits)

    @property
    def raw_min(self) -> int:
        return -(1 << (self.word - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.word - 1)) - 1 if self.signed else (1 << self.word) - 1

    @property
    def minimum(self) -> float:
        return self.raw_min * self.lsb

    @property
    def maximum(self) -> float:
        return self.raw_max * self.lsb

    def to_raw(self, value: float) -> int:
        """round(value / lsb) half away from zero, saturated to the word."""
        return clamp(round_half_away(math.ldexp(value, self.frac_bits)), self.raw_min,
                     self.raw_max)

    def to_float(self, raw: int) -> float:
        return math.ldexp(float(raw), -self.frac_bits)


#: Every format of the step by role. Fraction bits are what the shifts are made of.
FORMATS: dict[str, QFormat] = {
    "X": QFormat(10, 21),            # position, velocity, reference, errors, p.e. amplitudes
    "PHASE": QFormat(0, 32, signed=False),  # p.e. phase and phase increment [turns]
    "UNIT": QFormat(1, 30),          # sine / exp tables, sat(v), exp(-(v/v0)^2), w1, w2
    "DT": QFormat(0, 31),            # dt [s]
    "ACC": QFormat(23, 40, 64),      # error-integral and theta_hat accumulators
    "USE": QFormat(7, 24),           # their multiplier words (= CTRL_TELEMETRY theta Q7.24)
    "GAIN": QFormat(12, 19),         # kp, kd, ki
    "PB": QFormat(8, 23),            # b_e^T P
    "S": QFormat(6, 25),             # s = b_e^T P e, w_i s, dead zone
    "INV": QFormat(16, 15),          # 1/v0, 1/vc [s/m]
    "R": QFormat(39, 24, 64),        # r = |v| / v0 (exp-table argument)
    "DTG": QFormat(2, 29),           # dt * gamma_i
    "DTGS": QFormat(0, 31),          # dt * gamma_i * sigma_mod
    "WIDE": QFormat(31, 32, 64),     # force terms before the output rounding
    "F": QFormat(15, 16),            # force command, F_hat, force limit (= FORCE_CMD)
}

FX, FUNIT, FDT, FACC, FUSE = (FORMATS[k] for k in ("X", "UNIT", "DT", "ACC", "USE"))
FGAIN, FPB, FS, FINV, FR, FDTG, FDTGS, FWIDE, FF = (
    FORMATS[k] for k in ("GAIN", "PB", "S", "INV", "R", "DTG", "DTGS", "WIDE", "F"))

#: Accumulators (integral, theta) are clamped to what their use word can hold.
ACC_USE_SHIFT = FACC.frac_bits - FUSE.frac_bits
ACC_MAX = INT32_MAX << ACC_USE_SHIFT
ACC_MIN = -ACC_MAX

FC_MAX_TONES = 4  # p.e. sinusoids the step can add to the reference


def c_typedef(role: str) -> str:
    """C type name of a format role, carrying the format in its name: ``fc_acc_t``."""
    if role not in FORMATS:
        raise KeyError(f"unknown format role {role!r}")
    return f"fc_{role.lower()}_t"


@dataclass(frozen=True)
class Shift:
    """A rounding shift of the step: product format (a x b) minus result format."""

    a: str
    b: str | None  # None: a plain re-scaling of `a` (no product)
    result: str
    what: str
    left: bool = False  # a left shift (to more fraction bits), made with `asl`

    @property
    def bits(self) -> int:
        frac = FORMATS[self.a].frac_bits + (FORMATS[self.b].frac_bits if self.b else 0)
        diff = frac - FORMATS[self.result].frac_bits
        return -diff if self.left else diff

    @property
    def text(self) -> str:
        src = f"{self.a} x {self.b}" if self.b else self.a
        return f"{src} -> {self.result}{' (left)' if self.left else ''}: {self.what}"


#: Every shift of the step by name (C: FC_SH_<NAME>), in the order the step uses them.
SHIFTS: dict[str, Shift] = {
    "PE": Shift("X", "UNIT", "X", "p.e. amplitude * sin"),
    "INTEG": Shift("DT", "X", "ACC", "dt * ex"),
    "AD": Shift("X", None, "WIDE", "ad", left=True),
    "GAIN_X": Shift("GAIN", "X", "WIDE", "kp * ex, kd * ev"),
    "GAIN_I": Shift("GAIN", "USE", "WIDE", "ki * I"),
    "SAT": Shift("X", "INV", "UNIT", "v / vc"),
    "R": Shift("X", "INV", "R", "|v| / v0"),
    "FHAT_V": Shift("USE", "X", "WIDE", "theta_0 * v"),
    "FHAT_W": Shift("USE", "UNIT", "WIDE", "theta_i * w_i"),
    "S_I": Shift("PB", "USE", "ACC", "pb0 * I"),
    "S_X": Shift("PB", "X", "ACC", "pb1 * ex, pb2 * ev"),
    "S": Shift("ACC", None, "S", "s from Q.40"),
    "WS_V": Shift("X", "S", "S", "v * s"),
    "WS_W": Shift("UNIT", "S", "S", "w_i * s"),
    "DTH": Shift("DTG", "S", "ACC", "dt gamma_i * w_i s"),
    "LEAK": Shift("DTGS", "USE", "ACC", "dt gamma_i sigma_mod * (theta - theta0)"),
    "OUT": Shift("WIDE", None, "F", "force sum to Q15.16"),
}
SH_PE, SH_INTEG, SH_AD, SH_GAIN_X, SH_GAIN_I, SH_SAT, SH_R, SH_FHAT_V, SH_FHAT_W, SH_S_I, \
    SH_S_X, SH_S, SH_WS_V, SH_WS_W, SH_DTH, SH_LEAK, SH_OUT = (s.bits for s in SHIFTS.values())

ONE = 1 << FUNIT.frac_bits  # 1.0 in Q1.30
QUARTER_TURN = 1 << 30  # pi/2 in U0.32 turns

# --------------------------------------------------------------------------- tables

SIN_QUARTER_BITS = 10            # 1024 intervals per quarter wave
SIN_FRAC_BITS = 30 - SIN_QUARTER_BITS  # phase bits below the index (quadrant: top 2 bits)
SIN_TABLE_LEN = (1 << SIN_QUARTER_BITS) + 2  # + pi/2 itself + one guard entry
EXP_STEP_BITS = 8                # exp table step 2^-8 in r = |v|/v0
EXP_R_MAX = 5                    # exp(-25) = 1.4e-11 < half an LSB of Q1.30: zero beyond
EXP_INTERVALS = EXP_R_MAX << EXP_STEP_BITS
EXP_TABLE_LEN = EXP_INTERVALS + 1
EXP_FRAC_BITS = FR.frac_bits - EXP_STEP_BITS
SIN_MASK = (1 << SIN_FRAC_BITS) - 1  # interpolation bits of a phase
EXP_MASK = (1 << EXP_FRAC_BITS) - 1  # interpolation bits of r
EXP_LIMIT = EXP_INTERVALS << EXP_FRAC_BITS  # r at or beyond: exp = 0


@dataclass(frozen=True)
class Tables:
    """The step's lookup tables (Q1.30 entries)."""

    sine: tuple[int, ...]  # sin(i * (pi/2) / 1024), i = 0 .. 1025 (last: guard)
    exp: tuple[int, ...]   # exp(-(i / 256)^2), i = 0 .. 1280


def generate_tables() -> Tables:
    """The one generator of the sine and exp tables (Python model and fc_tables.h)."""
    h_sin = (math.pi / 2.0) / (1 << SIN_QUARTER_BITS)
    sine = tuple(FUNIT.to_raw(math.sin(i * h_sin)) for i in range(SIN_TABLE_LEN))
    h_exp = math.ldexp(1.0, -EXP_STEP_BITS)
    exp = tuple(FUNIT.to_raw(math.exp(-(i * h_exp) ** 2)) for i in range(EXP_TABLE_LEN))
    return Tables(sine, exp)


def sin_table_error_bound() -> float:
    """Max |sin lookup - sin| (units of 1): h^2/8 max|sin''| + entry and interpolation
    roundings (half an LSB of Q1.30 each)."""
    h = (math.pi / 2.0) / (1 << SIN_QUARTER_BITS)
    return h * h / 8.0 + FUNIT.lsb


def exp_table_error_bound() -> float:
    """Max |exp lookup - exp(-r^2)| for the lookup's own r: h^2/8 max|f''| (= 2, at r = 0),
    entry and interpolation roundings, and the zero beyond r = EXP_R_MAX."""
    h = math.ldexp(1.0, -EXP_STEP_BITS)
    return h * h / 8.0 * 2.0 + FUNIT.lsb + math.exp(-EXP_R_MAX**2)


EXP_MAX_SLOPE = math.sqrt(2.0 / math.e)  # max |d/dr exp(-r^2)|, at r = 1/sqrt(2)

# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class QRow:
    """One documented signal or parameter of the step."""

    signal: str
    fmt: QFormat
    range: str
    resolution: str
    why: str


def _row(signal: str, key: str, rng: str, res: str, why: str) -> QRow:
    return QRow(signal, FORMATS[key], rng, res, why)


Q_TABLE: tuple[QRow, ...] = (
    _row("position x", "X", "+-1024 m", "0.477 um",
         "= FEEDBACK.Position (Q2.21, 24 bit), sign-extended: nothing lost on the wire; "
         "10 integer bits leave headroom for xd - x and the 1 m step task"),
    _row("velocity v = w0", "X", "+-1024 m/s", "0.477 um/s (vc = 210 LSB)",
         "= FEEDBACK.Velocity; is also regressor entry w0 (exact, no extra rounding)"),
    _row("reference xd, vd, ad (nominal)", "X", "+-1024 m, m/s, m/s^2", "0.477 u",
         "same word as x, v so ex = xd - x and ev = vd - v are exact integer differences"),
    _row("errors ex, ev; xd + p.e. etc.", "X", "+-1024", "0.477 u",
         "int64 difference saturated to int32 (only reachable with absurd inputs)"),
    _row("p.e. amplitudes A, A w, A w^2", "X", "+-1024", "0.477 u",
         "products with the Q1.30 sine give the reference word directly (shift 30)"),
    _row("p.e. phase, phase increment", "PHASE", "[0, 1) turn", "2^-32 turn",
         "uint32 accumulator that wraps modulo one turn by design (well-defined unsigned "
         "overflow in C); increment = round(hz dt 2^32), frequency error <= 2^-33/dt Hz"),
    _row("sine table, sin/cos", "UNIT", "[-1, 1]", "9.3e-10",
         "quarter wave, 1024 intervals + guard entry, linear interpolation on the low 20 "
         "phase bits: error <= h^2/8 + 2^-30 = 2.9e-7"),
    _row("dt", "DT", "[0, 1) s", "4.7e-10 s", "integral increment dt ex; 1 ms -> rel. 1.6e-7"),
    _row("error integral accumulator", "ACC", "+-128 m s (clamped)", "9.1e-13 m s",
         "int64; 40 fraction bits so dt * ex (>= 4.8e-10 m s per LSB of ex) is kept "
         "to 2^-41, i.e. not lost as it would be in Q.21"),
    _row("error integral use word", "USE", "+-128 m s", "6.0e-8 m s",
         "int32 multiplier of ki and pb0: accumulator rounded by 16 bits"),
    _row("gains kp, kd, ki", "GAIN", "+-4096", "1.9e-6",
         "thesis gains 3, 6, 4 exact; 12 integer bits for retuned bandwidths"),
    _row("P row pb = b_e^T P", "PB", "+-256", "1.2e-7",
         "Lyapunov solve at init (0.125, 0.679, 0.196 for Q = I): relative error < 1e-6"),
    _row("s = pb . e", "S", "+-64 (saturated)", "3.0e-8",
         "sum formed in Q.40 int64, rounded once; observed |s| < 1 on the baseline tasks"),
    _row("dead zone", "S", "+-64", "3.0e-8", "compared with |s| in the same word"),
    _row("1/v0, 1/vc", "INV", "+-65536 s/m", "3.1e-5 s/m",
         "1000 and 10000 exact; v0, vc >= 1.5e-5 m/s representable"),
    _row("sat(v) = w1", "UNIT", "[-1, 1]", "9.3e-10", "v * (1/vc) rounded by 6 bits, clamped"),
    _row("r = |v|/v0", "R", "[0, 2^39)", "6.0e-8",
         "int64 table argument: index = r >> 16 (step 2^-8), 16 interpolation bits"),
    _row("exp table, exp(-(v/v0)^2)", "UNIT", "[0, 1]", "9.3e-10",
         "1281 entries on r in [0, 5], linear interpolation, 0 beyond: error <= 3.8e-6"),
    _row("w2 = sat(v) exp(-(v/v0)^2)", "UNIT", "[-1, 1]", "9.3e-10", "Q1.30 product, shift 30"),
    _row("w_i s (adaptation products)", "S", "+-64 (saturated)", "3.0e-8",
         "int32 so that dt gamma_i (w_i s) is one more 32x32 multiply; rounding -> "
         "increment error dt gamma 1.5e-8 = 1.5e-10/step for gamma = 10"),
    _row("dt gamma_i", "DTG", "[0, 4)", "1.9e-9",
         "gamma up to 4000 at 1 kHz; product with w_i s lands in Q.54 -> Q.40"),
    _row("dt gamma_i sigma_mod", "DTGS", "[0, 1)", "4.7e-10", "leakage factor per step"),
    _row("theta_hat accumulator (b, alpha0, alpha1)", "ACC", "+-128 (clamped)", "9.1e-13",
         "int64; the increment (dt gamma_i)(w_i s) is formed exactly in Q.54 and rounded "
         "once to 2^-41. With the telemetry's 24 bits, increments below 3e-8 (|w s| < 3e-6 "
         "at gamma = 10) would vanish: tests/controller/fixed/test_step.py and the "
         "compare word-length sweep show it"),
    _row("theta_hat use word", "USE", "+-128", "6.0e-8",
         "= CTRL_TELEMETRY BHat/Alpha0Hat/Alpha1Hat Q7.24; multiplier of w in F_hat"),
    _row("theta0, theta_min, theta_max", "ACC", "+-128", "9.1e-13", "accumulator format"),
    _row("force terms (ad, kp ex, kd ev, ki I, theta_i w_i)", "WIDE", "+-2^31 N", "2.3e-10 N",
         "each product rounded to Q.32, summed in int64 (< 2^58 each), rounded once to "
         "Q15.16: output error <= 2^-17 N + 6 * 2^-33 N"),
    _row("force command u, F_hat, force limit", "F", "+-32768 N", "15.3 uN",
         "= FORCE_CMD.Force and CTRL_TELEMETRY.FHat Q15.16; clamped to +-force_limit "
         "(symmetric, never INT32_MIN)"),
)


def format_table(rows: tuple[QRow, ...] = Q_TABLE) -> str:
    """The table as aligned plain text (for reports and the compare summary)."""
    head = ("signal", "format", "word", "range", "resolution", "why")
    body = [(r.signal, r.fmt.name, r.fmt.ctype, r.range, r.resolution, r.why) for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(5)]
    lines = []
    for cells in [head, *body]:
        lines.append("  ".join(c.ljust(w) for c, w in zip(cells[:5], widths, strict=True))
                     + "  " + cells[5])
    return "\n".join(lines)


# --------------------------------------------------------------------------- helpers


def round_half_away(q: float) -> int:
    """Nearest integer to a double, ties away from zero (exact for every finite double)."""
    i = math.trunc(q)
    if abs(q - i) >= 0.5:  # q - trunc(q) is exact
        i += 1 if q > 0 else -1
    return i


def clamp(x: int, lo: int, hi: int) -> int:
    """min(max(x, lo), hi), in this order (as the C macro)."""
    return hi if x > hi else lo if x < lo else x


def sat_s32(x: int) -> int:
    """Saturate to int32 (C: fc_sat_s32 on an int64 argument)."""
    return INT32_MAX if x > INT32_MAX else INT32_MIN if x < INT32_MIN else x


def rshift_round(x: int, n: int) -> int:
    """x / 2^n rounded half away from zero (C: fc_rnd, on the int64 magnitude)."""
    if n <= 0:
        return x
    h = 1 << (n - 1)
    return (x + h) >> n if x >= 0 else -((h - x) >> n)


def mul_q(a: int, b: int, shift: int) -> int:
    """Exact int32 x int32 product, rounded half away from zero by `shift` bits."""
    return rshift_round(a * b, shift)


def asl(x: int, n: int) -> int:
    """x * 2^n (C: fc_asl, a multiplication, since << of a negative value is undefined)."""
    return x * (1 << n)
