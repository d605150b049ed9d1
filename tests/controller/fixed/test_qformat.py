"""Number formats (controller.fixed.qformat): helpers with C semantics, the table, the lookup
tables and their a-priori error bounds, agreement with the DBC's wire formats."""

from __future__ import annotations

import math
import runpy
from fractions import Fraction
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.bus.own import dbc
from controller.fixed import qformat as q
from controller.fixed.step import fc_exp_q30, fc_sin_q30

ROOT = Path(__file__).resolve().parents[3]
I32 = st.integers(q.INT32_MIN, q.INT32_MAX)
I64 = st.integers(q.INT64_MIN, q.INT64_MAX)


def _round_half_away_exact(x: Fraction) -> int:
    n = math.floor(abs(x) + Fraction(1, 2))
    return n if x >= 0 else -n


@given(I64, st.integers(0, 63))
def test_rshift_round_is_round_half_away(x: int, n: int) -> None:
    assert q.rshift_round(x, n) == _round_half_away_exact(Fraction(x, 1 << n))


def test_rshift_round_ties_and_signs() -> None:
    assert [q.rshift_round(v, 1) for v in (-3, -2, -1, 0, 1, 2, 3)] == [-2, -1, -1, 0, 1, 1, 2]
    assert q.rshift_round(q.INT64_MIN, 63) == -1
    assert q.rshift_round(q.INT64_MAX, 1) == 1 << 62


@given(I32, I32, st.integers(0, 62))
def test_mul_q_exact_product_rounded(a: int, b: int, n: int) -> None:
    assert q.mul_q(a, b, n) == _round_half_away_exact(Fraction(a * b, 1 << n))
    assert abs(a * b) <= 1 << 62  # int32 x int32 always fits int64


def test_python_c_traps_documented() -> None:
    """The traps the helpers exist for: Python's // and >> floor, C's / truncates and its >>
    of a negative value is implementation-defined, so the step never divides and never
    shifts a negative right: rshift_round shifts the magnitude (half away from zero)."""
    assert -7 // 2 == -4 and -7 >> 1 == -4  # Python: floor
    assert q.rshift_round(-7, 1) == -4 and q.rshift_round(7, 1) == 4  # +-3.5 -> +-4
    assert q.rshift_round(-5, 2) == -1 and q.rshift_round(-6, 2) == -2  # -1.25, -1.5
    assert q.asl(-3, 4) == -48  # C: a multiplication (<< of a negative is undefined)


@given(st.integers(-(1 << 70), 1 << 70))
def test_sat_s32(x: int) -> None:
    assert q.sat_s32(x) == min(max(x, q.INT32_MIN), q.INT32_MAX)


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_to_raw_rounds_half_away_like_the_wire(value: float) -> None:
    fmt = q.FX
    assert fmt.to_raw(value) == q.clamp(_round_half_away_exact(Fraction(value) * (1 << 21)),
                                        fmt.raw_min, fmt.raw_max)


def test_formats_are_consistent() -> None:
    for key, fmt in q.FORMATS.items():
        assert fmt.int_bits + fmt.frac_bits + int(fmt.signed) == fmt.word, key
        assert fmt.word in (32, 64)
    assert q.ACC_MAX >> q.ACC_USE_SHIFT == q.INT32_MAX


def test_io_formats_equal_the_wire() -> None:
    """Inputs Q.21 and the force Q15.16 as the DBC carries them: nothing lost on the wire."""
    for sig in ("Position", "Velocity"):
        f = dbc.signal_format("FEEDBACK", sig)
        assert f.frac_bits == q.FX.frac_bits
        assert f.signed and f.bits <= q.FX.word
    force = dbc.signal_format("FORCE_CMD", "Force")
    assert (force.frac_bits, force.bits) == (q.FF.frac_bits, q.FF.word)
    assert q.FF.raw_max == force.raw_max
    for sig in ("BHat", "Alpha0Hat", "Alpha1Hat"):
        f = dbc.signal_format("CTRL_TELEMETRY", sig)
        assert (f.frac_bits, f.bits) == (q.FUSE.frac_bits, q.FUSE.word)
    fhat = dbc.signal_format("CTRL_TELEMETRY", "FHat")
    assert (fhat.frac_bits, fhat.bits) == (q.FF.frac_bits, q.FF.word)


def test_table_documents_every_signal() -> None:
    text = q.format_table().lower()
    for needle in ("position", "velocity", "reference", "integral", "gains", "pb", "s = pb",
                   "sat(v)", "exp", "w2", "theta_hat accumulator", "force command",
                   "phase", "sine table", "dt gamma"):
        assert needle in text, needle
    for row in q.Q_TABLE:
        assert row.fmt in q.FORMATS.values() and row.why


def test_headers_equal_generator_output() -> None:
    """firmware_ref/fc_formats.h and fc_tables.h are exactly what gen_header.py renders
    from controller.fixed (formats, shifts, limits, structs, tables)."""
    mod = runpy.run_path(str(ROOT / "firmware_ref" / "gen_header.py"))
    for name, render in mod["HEADERS"].items():
        assert (ROOT / "firmware_ref" / name).read_text() == render(), name
    assert mod["main"](["--check"]) == 0


def test_tables_shape() -> None:
    t = q.generate_tables()
    assert len(t.sine) == q.SIN_TABLE_LEN and len(t.exp) == q.EXP_TABLE_LEN
    assert t.sine[0] == 0 and t.sine[1 << q.SIN_QUARTER_BITS] == 1 << 30
    assert t.exp[0] == 1 << 30 and t.exp[-1] == 0
    assert all(a <= b for a, b in zip(t.sine[:1025], t.sine[1:1025], strict=False))
    assert all(a >= b for a, b in zip(t.exp, t.exp[1:], strict=False))


def test_sine_lookup_within_its_bound() -> None:
    """Dense sweep over all four quadrants (and the wrap) against math.sin."""
    rng = np.random.default_rng(1)
    phases = np.concatenate([np.arange(0, 1 << 32, 4099, dtype=np.int64),
                             rng.integers(0, 1 << 32, 20000),
                             np.array([0, 1 << 30, 1 << 31, 3 << 30, (1 << 32) - 1])])
    worst = 0.0
    for ph in phases.tolist():
        got = fc_sin_q30(ph) / 2.0**30
        worst = max(worst, abs(got - math.sin(2.0 * math.pi * ph / 2.0**32)))
    assert worst <= q.sin_table_error_bound()
    assert worst > 0.2 * q.sin_table_error_bound()  # the bound is not vacuous


def test_exp_lookup_within_its_bound() -> None:
    inv_v0 = q.FINV.to_raw(1000.0)
    worst = 0.0
    for raw_v in range(-12000, 12000, 3):
        got = fc_exp_q30(raw_v, inv_v0) / 2.0**30
        r = abs(raw_v) * (inv_v0 / 2.0**15) / 2.0**21
        worst = max(worst, abs(got - math.exp(-r * r)))
    assert worst <= q.exp_table_error_bound() + q.EXP_MAX_SLOPE * q.FR.lsb / 2
    assert fc_exp_q30(q.INT32_MIN, inv_v0) == 0 and fc_exp_q30(q.INT32_MAX, inv_v0) == 0
