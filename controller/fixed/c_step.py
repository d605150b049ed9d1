"""The C step of ``firmware_ref/`` from Python: build with make, load libfc.so with ctypes.

`build` runs the firmware Makefile into a build directory (default
``firmware_ref/build/``); `CStep` holds a loaded library and converts between the
`controller.fixed.step` dataclasses and the C structs, whose ctypes declarations are made
from the same member declarations the C header is generated from (sizes checked against
the library); `CFixedCompensator` is the Controller protocol around the C step, with the
same boundary quantisation as `FixedAdaptiveCompensator`, so that a closed loop gives the
identical trace.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
from dataclasses import fields
from pathlib import Path
from typing import Any

from controller.fixed.compensator import fixed_params, quantize_input, telemetry_of
from controller.fixed.qformat import FC_MAX_TONES, FF, FORMATS
from controller.fixed.step import STRUCTS, FcInput, FcOutput, FcParams, FcState, member
from controller.law.base import RefSample
from controller.law.params import ControllerParams
from controller.law.reference import Tone

FIRMWARE_DIR = Path(__file__).resolve().parent.parent.parent / "firmware_ref"
DEFAULT_BUILD = FIRMWARE_DIR / "build"

_CTYPES = {(32, True): ctypes.c_int32, (32, False): ctypes.c_uint32,
           (64, True): ctypes.c_int64, (64, False): ctypes.c_uint64}


def ctype_of(role: str | None) -> type:
    """The ctypes integer of a format role (None: int32 flag / count)."""
    if role is None:
        return ctypes.c_int32
    fmt = FORMATS[role]
    return _CTYPES[(fmt.word, fmt.signed)]


def c_structure(cls: type) -> type[ctypes.Structure]:
    """A ctypes.Structure with the members of a `controller.fixed.step` struct."""
    members = []
    for f in fields(cls):
        role, n, _ = member(f)
        members.append((f.name, ctype_of(role) * n if n > 1 else ctype_of(role)))
    name = cls.__name__[2:]
    return type(f"C{name}", (ctypes.Structure,), {"_fields_": members,
                                                  "__doc__": f"fc_{name.lower()}_t"})


CParams, CState, CInput, COutput = (c_structure(c) for c in (FcParams, FcState, FcInput,
                                                              FcOutput))
_I64, _I32, _U32 = ctypes.c_int64, ctypes.c_int32, ctypes.c_uint32
_I32_MIN, _I32_MAX = -(1 << 31), (1 << 31) - 1


def build(build_dir: str | Path | None = None, targets: tuple[str, ...] = ("so",),
          cc: str | None = None, quiet: bool = True) -> Path:
    """Run ``make -C firmware_ref BUILD=<dir> <targets>``; returns the build directory."""
    out = Path(build_dir) if build_dir is not None else DEFAULT_BUILD
    cmd = ["make", "-C", str(FIRMWARE_DIR), f"BUILD={out.resolve()}", *targets]
    if cc is not None:
        cmd.append(f"CC={cc}")
    if quiet:
        cmd.insert(1, "-s")
    env = {k: v for k, v in os.environ.items() if k not in ("CFLAGS", "MAKEFLAGS")}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stdout}{res.stderr}")
    return out


def word_range(ctype: type) -> tuple[int, int]:
    """[min, max] of a ctypes integer type."""
    bits = 8 * ctypes.sizeof(ctype)
    signed = ctype(-1).value < 0
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)


def _checked_word(where: str, ctype: type, value: object) -> int:
    lo, hi = word_range(ctype)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{where} = {value!r} does not fit {ctype.__name__} [{lo}, {hi}]; "
                         "ctypes would wrap it silently")
    return value


def _to_struct(cls: type[ctypes.Structure], obj: object) -> Any:
    """A C struct with the words of a `controller.fixed.step` dataclass, each checked to
    fit its C type (ctypes itself truncates out-of-range ints without a word)."""
    c = cls()
    for name, ctype in cls._fields_:  # type: ignore[misc]
        value = getattr(obj, name)
        where = f"fc_{cls.__name__[1:].lower()}_t.{name}"
        if isinstance(value, tuple):
            arr = getattr(c, name)
            base = ctype._type_
            if len(value) != len(arr):
                raise ValueError(f"{where} has {len(value)} words, the C array {len(arr)}")
            for i, x in enumerate(value):
                arr[i] = _checked_word(f"{where}[{i}]", base, x)
        else:
            setattr(c, name, _checked_word(where, ctype, value))
    return c


def _state_from_c(c: Any) -> FcState:
    return FcState(c.integ, tuple(c.theta), tuple(c.phase))


class CStep:
    """libfc.so loaded with ctypes: fc_init / fc_step on the Python dataclasses."""

    def __init__(self, library: str | Path | None = None) -> None:
        path = Path(library) if library is not None else build() / "libfc.so"
        self.path = path
        self.lib = lib = ctypes.CDLL(str(path))
        lib.fc_init.argtypes = [ctypes.POINTER(CParams), ctypes.POINTER(CState)]
        lib.fc_init.restype = None
        lib.fc_step.argtypes = [ctypes.POINTER(CParams), ctypes.POINTER(CState),
                                ctypes.POINTER(CInput), ctypes.POINTER(COutput)]
        lib.fc_step.restype = None
        lib.fc_sin_q30.argtypes, lib.fc_sin_q30.restype = [_U32], _I32
        lib.fc_exp_q30.argtypes, lib.fc_exp_q30.restype = [_I32, _I32], _I32
        for name, args, res in (("fcx_sat_s32", [_I64], _I32),
                                ("fcx_rnd", [_I64, ctypes.c_int], _I64),
                                ("fcx_mul_q", [_I32, _I32, ctypes.c_int], _I64),
                                ("fcx_asl", [_I64, ctypes.c_int], _I64),
                                ("fcx_clamp64", [_I64, _I64, _I64], _I64)):
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
        for name, cls in zip(STRUCTS, (CParams, CState, CInput, COutput), strict=True):
            fn = getattr(lib, f"fcx_sizeof_{name}")
            fn.restype = ctypes.c_size_t
            if fn() != ctypes.sizeof(cls):
                raise RuntimeError(f"sizeof fc_{name}_t = {fn()} in C, "
                                   f"{ctypes.sizeof(cls)} in controller.fixed.c_step")
        if lib.fcx_max_tones() != FC_MAX_TONES:
            raise RuntimeError("FC_MAX_TONES differs between the C build and "
                               "controller.fixed.qformat (regenerate fc_formats.h)")

    def params(self, p: FcParams) -> Any:
        return _to_struct(CParams, p)

    def init(self, p: FcParams) -> FcState:
        c = CState()
        self.lib.fc_init(ctypes.byref(self.params(p)), ctypes.byref(c))
        return _state_from_c(c)

    def step(self, p: FcParams, st: FcState, inp: FcInput) -> tuple[FcState, FcOutput]:
        """fc_step on copies: same signature as controller.fixed.step.fc_step."""
        cs, out = _to_struct(CState, st), COutput()
        self.lib.fc_step(ctypes.byref(self.params(p)), ctypes.byref(cs),
                         ctypes.byref(_to_struct(CInput, inp)), ctypes.byref(out))
        return _state_from_c(cs), FcOutput(out.force, out.f_hat, out.s)


class CFixedCompensator:
    """Controller protocol around the C step (state kept in a C struct between calls)."""

    name = "adaptive_c"
    generates_pe = True

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3,
                 pe: tuple[Tone, ...] = (), *, step: CStep | None = None) -> None:
        self.params = params or ControllerParams()
        self.dt = dt
        self.pe = tuple(pe)
        self.c = step or CStep()
        self.fixed = fixed_params(self.params, dt, self.pe)
        self._p = self.c.params(self.fixed)
        self._s = CState()
        self._in = CInput()
        self._out = COutput()
        self._step = self.c.lib.fc_step
        self.reset()

    def reset(self) -> None:
        self.c.lib.fc_init(ctypes.byref(self._p), ctypes.byref(self._s))
        self._out = COutput()

    @property
    def state(self) -> FcState:
        return _state_from_c(self._s)

    def step_raw(self, inputs: FcInput) -> FcOutput:
        i = self._in
        for name in ("x", "v", "xd", "vd", "ad"):
            value = getattr(inputs, name)
            if type(value) is not int or not _I32_MIN <= value <= _I32_MAX:
                _checked_word(f"fc_input_t.{name}", ctypes.c_int32, value)
        i.x, i.v, i.xd, i.vd, i.ad = inputs.x, inputs.v, inputs.xd, inputs.vd, inputs.ad
        self._step(ctypes.byref(self._p), ctypes.byref(self._s), ctypes.byref(i),
                   ctypes.byref(self._out))
        o = self._out
        return FcOutput(o.force, o.f_hat, o.s)

    def step(self, x: float, v: float, ref: RefSample) -> float:
        return FF.to_float(self.step_raw(quantize_input(x, v, ref)).force)

    def telemetry(self) -> dict[str, float]:
        o = self._out
        return telemetry_of(self.state, FcOutput(o.force, o.f_hat, o.s))
