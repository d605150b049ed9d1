"""The C step (firmware_ref/): warning-free gcc and clang builds, no floating point, C
replay == golden vectors, UBSan/ASan replay, ctypes vs the Python model on generated and
extreme inputs, and a closed loop with the C step giving the identical trace."""

from __future__ import annotations

import ctypes
import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.bench.closed_loop import run_closed_loop
from controller.fixed import qformat as q
from controller.fixed.c_step import FIRMWARE_DIR, CFixedCompensator, CStep, build
from controller.fixed.compensator import FixedAdaptiveCompensator, fixed_params
from controller.fixed.step import (
    FcInput,
    FcParams,
    FcState,
    fc_exp_q30,
    fc_pe_reference,
    fc_sin_q30,
    fc_step,
    unflatten,
)
from controller.fixed.vectors import Vectors, format_vectors, parse_vectors, replay_python
from controller.law.params import ControllerParams
from controller.law.reference import Reference, Tone, task
from plant_emulator.plant.stepper import Plant

VECTORS = sorted((FIRMWARE_DIR / "vectors").glob("*.csv"))
GOLDEN_PARAMS = parse_vectors(VECTORS[0].read_text()).params
COMPILERS = [cc for cc in ("gcc", "clang") if shutil.which(cc)]
SETTINGS = settings(max_examples=250, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

# word kinds of the structs in member order (see fc.h)
PARAM_KINDS = ["i64"] * 5 + ["i32"] * 31 + ["u32"] * 8
STATE_KINDS = ["i64"] * 4 + ["u32"] * 4
INPUT_KINDS = ["i32"] * 5
BOUNDS = {"i64": (q.INT64_MIN, q.INT64_MAX), "i32": (q.INT32_MIN, q.INT32_MAX),
          "u32": (0, q.UINT32_MASK)}


@pytest.fixture(scope="session", params=COMPILERS)
def build_dir(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
              ) -> Path:
    """firmware_ref built (all + sanitize) with one compiler into a fresh directory."""
    cc = request.param
    out = tmp_path_factory.mktemp(f"fc_{cc}")
    res = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={out}", f"CC={cc}",
                          "all", "sanitize", "check-nofloat"],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "warning" not in (res.stdout + res.stderr).lower()
    return out


@pytest.fixture(scope="session")
def cstep(build_dir: Path) -> CStep:
    return CStep(build_dir / "libfc.so")


def _golden_text(path: Path) -> str:
    return "".join(line for line in path.read_text().splitlines(keepends=True)
                   if not line.startswith("#"))


def _replay(binary: Path, path: Path | str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(binary), *args, str(path)], capture_output=True, text=True,
                          check=False, timeout=120)


# --------------------------------------------------------------------------- build checks


def test_step_source_has_no_floating_point() -> None:
    for name in ("fc.c", "fc.h", "fc_q.h", "fc_formats.h", "fc_tables.h"):
        text = (FIRMWARE_DIR / name).read_text()
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        assert not re.search(r"\b(float|double|long double)\b|\d\.\d|<math\.h>", code), name


def _general_regs_build(cc: str, src: str, obj: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([cc, "-std=c99", "-O2", "-mgeneral-regs-only", "-x", "c", "-c",
                           "-o", str(obj), "-"], input=src, capture_output=True, text=True,
                          check=False)


def _undefined(obj: Path) -> str:
    return subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True,
                          check=True).stdout.strip()


@pytest.mark.parametrize("cc", COMPILERS)
def test_step_compiles_with_general_registers_only(cc: str, tmp_path: Path) -> None:
    """With -mgeneral-regs-only a float use is a compile error (gcc) or a soft-float call
    (clang); fc.c compiles warning-free with it and calls nothing."""
    probe = _general_regs_build(cc, "int f(void){return 0;}\n", tmp_path / "p.o")
    if probe.returncode != 0:
        pytest.skip(f"{cc} has no -mgeneral-regs-only here")
    flt = _general_regs_build(cc, "double g(double a){return a*2.5;}\n", tmp_path / "g.o")
    assert flt.returncode != 0 or _undefined(tmp_path / "g.o")  # the control is detected
    res = subprocess.run([cc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion",
                          "-Werror", "-O2", "-mgeneral-regs-only", "-c",
                          str(FIRMWARE_DIR / "fc.c"), "-o", str(tmp_path / "fc.o")],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert _undefined(tmp_path / "fc.o") == ""


def test_nofloat_check_catches_float_code(build_dir: Path, tmp_path: Path) -> None:
    """Negative control for `make check-nofloat`: an fc.o with double math must fail."""
    fake = tmp_path / "fake"
    fake.mkdir()
    src = tmp_path / "f.c"
    src.write_text("double g(double a, int b) { return a * b + 1.5; }\n")
    subprocess.run(["gcc", "-O2", "-c", str(src), "-o", str(fake / "fc.o")], check=True)
    res = subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR), f"BUILD={fake}",
                          "check-nofloat"], capture_output=True, text=True, check=False)
    assert res.returncode != 0 and "floating-point" in res.stdout


def test_build_helper_and_struct_layout(tmp_path: Path) -> None:
    out = build(tmp_path / "b", targets=("so", "lib", "replay"))
    assert {p.name for p in out.iterdir()} >= {"libfc.so", "libfc.a", "replay"}
    c = CStep(out / "libfc.so")  # checks sizeof of all four structs and FC_MAX_TONES
    text = (FIRMWARE_DIR / "fc_formats.h").read_text()
    assert re.search(rf"#define FC_MAX_TONES {q.FC_MAX_TONES}\b", text)
    assert c.lib.fcx_max_tones() == q.FC_MAX_TONES


# --------------------------------------------------------------------------- bit-exactness


@pytest.mark.parametrize("path", VECTORS, ids=[p.stem for p in VECTORS])
def test_c_replay_equals_golden_vectors(build_dir: Path, path: Path) -> None:
    res = _replay(build_dir / "replay", path)
    assert res.returncode == 0, res.stderr
    assert res.stdout == _golden_text(path)


def _extreme_vectors(seed: int, steps: int) -> Vectors:
    """Arbitrary words (extremes likely) for params, state and inputs, Python outputs."""
    rng = np.random.default_rng(seed)

    def words(kinds: list[str]) -> list[int]:
        out = []
        for kind in kinds:
            lo, hi = BOUNDS[kind]
            r = rng.random()
            out.append(int(rng.choice([lo, hi, 0, -1 if lo < 0 else 1, lo + 1, hi - 1]))
                       if r < 0.35 else int(rng.integers(lo, hi, endpoint=True))
                       if r < 0.7 else int(rng.integers(-(1 << 20), 1 << 20))
                       if lo < 0 else int(rng.integers(0, 1 << 20)))
        return out

    params = unflatten(FcParams, words(PARAM_KINDS))
    state = unflatten(FcState, words(STATE_KINDS))
    inputs = [unflatten(FcInput, words(INPUT_KINDS)) for _ in range(steps)]
    return replay_python(Vectors(params, state, inputs))  # type: ignore[arg-type]


def test_sanitizer_build_replays_clean(build_dir: Path, tmp_path: Path) -> None:
    """UBSan + ASan (-fno-sanitize-recover=all): golden vectors and extreme words."""
    san = build_dir / "replay_san"
    for path in VECTORS:
        res = _replay(san, path)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        assert res.stdout == _golden_text(path)
    for seed in range(8):
        v = _extreme_vectors(seed, 250)
        f = tmp_path / f"extreme{seed}.csv"
        f.write_text(format_vectors(v))
        res = _replay(san, f)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        assert res.stdout == format_vectors(v)


def test_replay_rejects_bad_files(build_dir: Path, tmp_path: Path) -> None:
    good = _golden_text(VECTORS[0]).splitlines()
    cases = {
        "no_params": "\n".join(good[1:3]),
        "bad_tag": "\n".join([*good[:2], "stop,1,2,3,4,5"]),
        "int32_overflow": "\n".join([*good[:2], "step,2147483648,0,0,0,0"]),
        "garbage": "\n".join([*good[:2], "step,1,2,x,4,5"]),
        "short_params": "params,1,2,3\n",
    }
    for name, text in cases.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(text + "\n")
        res = _replay(build_dir / "replay", f)
        assert res.returncode == 2 and res.stderr.startswith("replay:"), name


def _words(kinds: list[str]) -> st.SearchStrategy[list[int]]:
    def one(kind: str) -> st.SearchStrategy[int]:
        lo, hi = BOUNDS[kind]
        edges = [lo, hi, 0, 1, lo + 1, hi - 1] + ([-1] if lo < 0 else [])
        return st.one_of(st.sampled_from(edges), st.integers(lo, hi),
                         st.integers(max(lo, -(1 << 24)), 1 << 24))
    return st.tuples(*(one(k) for k in kinds)).map(list)


@SETTINGS
@given(_words(PARAM_KINDS), _words(STATE_KINDS),
       st.lists(_words(INPUT_KINDS), min_size=1, max_size=4))
def test_ctypes_step_equals_python_on_arbitrary_words(cstep: CStep, pw: list[int],
                                                      sw: list[int], iw: list[list[int]]
                                                      ) -> None:
    """Any params / state / input words, extremes included: C == Python, word for word."""
    p, s_py = unflatten(FcParams, pw), unflatten(FcState, sw)
    s_c = s_py
    for words in iw:
        inp = unflatten(FcInput, words)
        s_py, o_py = fc_step(p, s_py, inp)  # type: ignore[arg-type]
        s_c, o_c = cstep.step(p, s_c, inp)  # type: ignore[arg-type]
        assert (s_c, o_c) == (s_py, o_py)


REALISTIC_X = st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, 1e-4, -1e-4, 5e-5]),
                        st.floats(-3e-4, 3e-4))


@SETTINGS
@given(st.floats(2.0, 20.0), st.floats(1.0, 80.0), st.floats(0.2, 3.0), st.booleans(),
       st.floats(0.0, 0.2), st.lists(st.tuples(st.floats(1e-4, 0.03), st.floats(0.5, 20.0),
                                              st.floats(-7.0, 7.0)), max_size=4),
       st.lists(st.tuples(REALISTIC_X, REALISTIC_X, REALISTIC_X, REALISTIC_X,
                          st.floats(-30.0, 30.0)), min_size=1, max_size=30))
def test_ctypes_step_equals_python_on_realistic_runs(
        cstep: CStep, kd: float, gamma: float, scale: float, projection: bool,
        sigma: float, tones: list[tuple[float, float, float]],
        steps: list[tuple[float, float, float, float, float]]) -> None:
    """Parameters converted from ControllerParams, float inputs quantised at the boundary."""
    params = dataclasses.replace(ControllerParams(), kd=kd, gamma=gamma, theta0_scale=scale,
                                 projection=projection, sigma_mod=sigma, dead_zone=1e-6,
                                 force_limit=25.0)
    pe = tuple(Tone(*t) for t in tones)
    py = FixedAdaptiveCompensator(params, 1e-3, pe)
    c = CFixedCompensator(params, 1e-3, pe, step=cstep)
    for x, v, xd, vd, ad in steps:
        from controller.law.base import RefSample

        ref = RefSample(xd, vd, ad)
        assert c.step(x, v, ref) == py.step(x, v, ref)
        assert c.state == py.state and c.telemetry() == py.telemetry()


@SETTINGS
@given(st.integers(q.INT64_MIN, q.INT64_MAX), st.integers(0, 63),
       st.integers(q.INT32_MIN, q.INT32_MAX), st.integers(q.INT32_MIN, q.INT32_MAX),
       st.integers(0, 62), st.integers(q.INT64_MIN, q.INT64_MAX),
       st.integers(q.INT64_MIN, q.INT64_MAX))
def test_ctypes_helpers_equal_python(cstep: CStep, x: int, n: int, a: int, b: int, m: int,
                                     y: int, z: int) -> None:
    lib = cstep.lib
    assert lib.fcx_rnd(x, n) == q.rshift_round(x, n)
    assert lib.fcx_sat_s32(x) == q.sat_s32(x)
    assert lib.fcx_mul_q(a, b, m) == q.mul_q(a, b, m)
    assert lib.fcx_asl(a, 31) == q.asl(a, 31)
    lo, hi = min(y, z), max(y, z)
    assert lib.fcx_clamp64(x, lo, hi) == q.clamp(x, lo, hi)
    assert lib.fc_sin_q30(x & q.UINT32_MASK) == fc_sin_q30(x & q.UINT32_MASK)
    assert lib.fc_exp_q30(a, b) == fc_exp_q30(a, b)


# --------------------------------------------------------------------------- closed loop


@pytest.mark.parametrize("task_name, pe", [("step", (Tone(0.02, 5.0),)),
                                           ("ramp", (Tone(0.01, 2.0),))])
def test_closed_loop_with_c_step_gives_identical_trace(cstep: CStep, task_name: str,
                                                       pe: tuple[Tone, ...]) -> None:
    ref = Reference(task(task_name))
    py = run_closed_loop(FixedAdaptiveCompensator(pe=pe), Plant(), ref, 4.0)
    c = run_closed_loop(CFixedCompensator(pe=pe, step=cstep), Plant(), ref, 4.0)
    assert py.names == c.names
    for name in py.names:
        assert np.array_equal(py[name], c[name]), name


def test_bench_mode_meets_the_target(build_dir: Path) -> None:
    """replay --bench runs the step in a C loop: well under 1 us per step."""
    res = _replay(build_dir / "replay", VECTORS[0], "--bench", "300000")
    assert res.returncode == 0, res.stderr
    fields = dict(kv.split("=") for kv in res.stdout.split())
    assert int(fields["steps"]) == 300000
    assert int(fields["ps_per_step"]) < 1_000_000


@SETTINGS
@given(st.lists(st.tuples(st.integers(q.INT32_MIN, q.INT32_MAX),
                          st.integers(q.INT32_MIN, q.INT32_MAX),
                          st.integers(q.INT32_MIN, q.INT32_MAX),
                          st.integers(0, q.UINT32_MASK), st.integers(0, q.UINT32_MASK)),
                min_size=0, max_size=q.FC_MAX_TONES),
       st.integers(-2, q.FC_MAX_TONES + 2), st.integers(q.INT32_MIN, q.INT32_MAX),
       st.integers(q.INT32_MIN, q.INT32_MAX), st.integers(q.INT32_MIN, q.INT32_MAX))
def test_ctypes_pe_reference_equals_python(cstep: CStep,
                                           tones: list[tuple[int, int, int, int, int]],
                                           n_tones: int, xd: int, vd: int, ad: int) -> None:
    """fc_pe_reference at any words (n_tones out of range is clamped, sums saturate)."""
    pad = [*tones, *([(0, 0, 0, 0, 0)] * (q.FC_MAX_TONES - len(tones)))]
    p = dataclasses.replace(GOLDEN_PARAMS, n_tones=n_tones,
                            pe_amp_x=tuple(w[0] for w in pad), pe_amp_v=tuple(w[1] for w in pad),
                            pe_amp_a=tuple(w[2] for w in pad), pe_inc=tuple(w[3] for w in pad),
                            pe_phase0=tuple(w[4] for w in pad))
    phase_py = list(p.pe_phase0)
    got_py = fc_pe_reference(p, phase_py, xd, vd, ad)
    phase_c = (ctypes.c_uint32 * q.FC_MAX_TONES)(*p.pe_phase0)
    words = [ctypes.c_int32(xd), ctypes.c_int32(vd), ctypes.c_int32(ad)]
    cstep.lib.fc_pe_reference(ctypes.byref(cstep.params(p)), phase_c,
                              *(ctypes.byref(w) for w in words))
    assert tuple(w.value for w in words) == got_py
    assert list(phase_c) == phase_py


def test_fixed_params_roundtrip_through_the_c_struct(cstep: CStep) -> None:
    fp = fixed_params(pe=(Tone(0.01, 2.0, 0.3), Tone(0.002, 7.0)))
    assert cstep.init(fp).phase == fp.pe_phase0
    golden = parse_vectors(VECTORS[0].read_text())
    assert cstep.init(golden.params) == golden.state


@pytest.mark.parametrize(("field", "value"), [("x", 2**31), ("v", -(2**31) - 1),
                                              ("ad", 2**40), ("xd", 1.5)])
def test_ctypes_wrapper_refuses_words_its_c_type_cannot_hold(cstep: CStep, field: str,
                                                             value: object) -> None:
    """x = 2^31 used to wrap to -2^31 in the C struct (+1000 N in C, -1000 N in Python)."""
    fp = fixed_params()
    words = {"x": 0, "v": 0, "xd": 0, "vd": 0, "ad": 0, field: value}
    inp = FcInput(**words)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=f"fc_input_t.{field} = .* does not fit c_int"):
        cstep.step(fp, cstep.init(fp), inp)
    comp = CFixedCompensator(step=cstep)
    with pytest.raises(ValueError, match=f"fc_input_t.{field}"):
        comp.step_raw(inp)
    bad = dataclasses.replace(fp, pe_inc=(2**32, 0, 0, 0))
    with pytest.raises(ValueError, match=r"fc_params_t.pe_inc\[0\] = 4294967296"):
        cstep.init(bad)
