"""The C frame layer of ``firmware_ref/`` (fc_cycle.h) from Python with ctypes.

`CCycleLib` declares the frame layer's functions on a loaded libfc.so (`CStep`) and the
structs, each size checked against the library: frames (`CFrame`), the receiver
(`CRx`, `CRxInfo`), the limits (`CLimits`) and the cycle itself (`CCycleState`, read for
the node's record). `CCycle` is one fc_cycle_t: a period's frames in, the frames to send
out, the nominal reference handed to C by a callback. Frames here are the C struct; the
python-can side is the drive profile's (`controller.drives.own_c`).
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Sequence
from typing import Any

from controller.fixed.c_step import COutput, CState, CStep
from controller.fixed.compensator import telemetry_of
from controller.fixed.qformat import FF, FX
from controller.fixed.step import FcOutput, FcParams, FcState

_U8, _U32, _I32 = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_int32

#: fc_rx_verdict_t in order: None = accepted, "own" = ignored (own ID), else the reason
#: (the names of controller/bus/own/frames.py and receiver.py)
VERDICTS: tuple[str | None, ...] = (None, "own", "UnknownId", "NotClassicCan", "WrongDlc",
                                    "BadCrc", "ReservedBits", "OutOfRange", "Repeated",
                                    "Older")
FC_CAN_EXTENDED, FC_CAN_REMOTE, FC_CAN_ERROR, FC_CAN_FD = 1, 2, 4, 8
#: fc_cycle's own stale check off (INT32_MAX periods): where the platform has no period
#: clock (lockstep) it supervises the silence itself and latches with `CCycle.latch`
NO_STALE_PERIODS = (1 << 31) - 1
#: frames one call may return (a period sends at most FORCE_CMD, two CTRL_STATUS, a page)
MAX_TX = 16


class CFrame(ctypes.Structure):
    """fc_can_frame_t"""

    _fields_ = [("id", _U32), ("dlc", _U8), ("len", _U8), ("flags", _U8),
                ("data", _U8 * 8)]


class CRx(ctypes.Structure):
    """fc_rx_t"""

    _fields_ = [("has_last", _U8 * 2), ("last", _U8 * 2), ("flags", _U32),
                ("received", _U32), ("accepted", _U32), ("ignored_own", _U32),
                ("lost", _U32), ("skips", _U32), ("rejected", _U32 * len(VERDICTS))]


class CRxInfo(ctypes.Structure):
    """fc_rx_info_t"""

    _fields_ = [("kind", ctypes.c_int), ("seq", ctypes.c_int), ("lost", _U32),
                ("advance", _U32), ("position", _I32), ("velocity", _I32), ("tick", _U32),
                ("mode", _U32), ("faults", _U32), ("alive", _U32)]


class CLimits(ctypes.Structure):
    """fc_limits_t"""

    _fields_ = [("x_min", _I32), ("x_max", _I32), ("v_max", _I32), ("u_max", _I32),
                ("stale_cycles", _I32)]


class CCycleState(ctypes.Structure):
    """fc_cycle_t (members in the order of fc_cycle.h)"""

    _fields_ = [("params", ctypes.c_void_p), ("lim", CLimits), ("state", CState),
                ("out", COutput), ("rx", CRx), ("tick", _I32), ("mode", _U32),
                ("latched", _U32), ("flags", _U32), ("alive_cmd", _U32),
                ("alive_status", _U32), ("alive_tele", _U32), ("snap", _I32 * 4),
                ("snap_tick", _I32), ("has_snapshot", ctypes.c_int), ("silent", _U32),
                ("periods", _U32), ("heartbeat_at", _I32), ("last_valid_period", _I32),
                ("tx_dropped", _U32), ("tx", ctypes.c_void_p), ("n_tx", ctypes.c_int),
                ("max_tx", ctypes.c_int)]


#: fc_ref_fn: (user, tick, fc_input_t *) fills xd, vd, ad
REF_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, _I32, ctypes.c_void_p)
_FRAMES = ctypes.POINTER(CFrame)


class CCycleLib:
    """libfc.so's frame layer (the step's library, loaded by `CStep`)."""

    def __init__(self, step: CStep | None = None) -> None:
        self.step = step = step if step is not None else CStep()
        lib = self.lib = step.lib
        for name, cls in (("can_frame", CFrame), ("rx", CRx), ("rx_info", CRxInfo),
                          ("limits", CLimits), ("cycle", CCycleState)):
            fn = getattr(lib, f"fcx_sizeof_{name}")
            fn.restype = ctypes.c_size_t
            if fn() != ctypes.sizeof(cls):
                raise RuntimeError(f"sizeof {name}: {fn()} in C, {ctypes.sizeof(cls)} in "
                                   "controller.fixed.c_cycle")
        self.cycle_size = ctypes.sizeof(CCycleState)
        lib.fc_rx_init.argtypes = [ctypes.POINTER(CRx)]
        lib.fc_rx_frame.argtypes = [ctypes.POINTER(CRx), _FRAMES, ctypes.POINTER(CRxInfo)]
        lib.fc_rx_frame.restype = ctypes.c_int
        lib.fc_rx_take_flags.argtypes = [ctypes.POINTER(CRx)]
        lib.fc_rx_take_flags.restype = _U32
        lib.fc_crc8_j1850.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.fc_crc8_j1850.restype = _U8
        lib.fc_cycle_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p,
                                      ctypes.POINTER(CLimits)]
        lib.fc_cycle.argtypes = [ctypes.c_void_p, _FRAMES, ctypes.c_int, _U32, REF_FN,
                                 ctypes.c_void_p, _FRAMES, ctypes.c_int]
        lib.fc_cycle.restype = ctypes.c_int
        lib.fc_cycle_rearm.argtypes = [ctypes.c_void_p]
        lib.fc_cycle_latch.argtypes = [ctypes.c_void_p, _U32, _FRAMES, ctypes.c_int]
        lib.fc_cycle_latch.restype = ctypes.c_int
        lib.fc_cycle_leave.argtypes = [ctypes.c_void_p, _FRAMES, ctypes.c_int]
        lib.fc_cycle_leave.restype = ctypes.c_int


def limit_words(x_min: float, x_max: float, v_max: float, force: float,
                stale_cycles: int) -> CLimits:
    """Hard limits (m, m/s, N) as fc_limits_t's inclusive wire words, exactly: the node
    passes x_min <= x <= x_max, |v| <= v_max, |u| <= force on the wire's values
    raw * 2^-frac (the wire's formats are the step's: fc_cycle.c checks it at build)."""
    q = FX.frac_bits
    return CLimits(math.ceil(math.ldexp(x_min, q)), math.floor(math.ldexp(x_max, q)),
                   math.floor(math.ldexp(v_max, q)),
                   min(math.floor(math.ldexp(force, FF.frac_bits)), (1 << 31) - 1),
                   stale_cycles)


#: the nominal reference words (xd, vd, ad; Q10.21) of a tick
RefWords = Callable[[int], tuple[int, int, int]]


class CCycle:
    """One fc_cycle_t: `period` hands C the frames received in a control period and
    returns the frames it sends; its tick, mode, fault latch and the step's words are
    read back for the record."""

    def __init__(self, lib: CCycleLib, params: FcParams, limits: CLimits,
                 ref: RefWords) -> None:
        self.lib = lib
        self._params = lib.step.params(params)  # fc_cycle_t keeps a pointer to it
        self._limits = limits
        self._ref_words = ref
        self._ref = REF_FN(self._fill_ref)  # kept alive as long as C may call it
        self._ref_error: BaseException | None = None
        self.c = CCycleState()
        self._tx = (CFrame * MAX_TX)()
        lib.lib.fc_cycle_init(ctypes.byref(self.c), ctypes.byref(self._params),
                              ctypes.byref(self._limits))

    def _fill_ref(self, _user: object, tick: int, inp: int) -> None:
        words = ctypes.cast(inp, ctypes.POINTER(_I32))  # fc_input_t: x, v, xd, vd, ad
        try:
            words[2], words[3], words[4] = self._ref_words(tick)
        except BaseException as exc:  # ctypes would print it and let C go on
            self._ref_error = exc  # raised by the call that made C ask (`_sent`)

    def _sent(self, n: int) -> list[CFrame]:
        if self._ref_error is not None:
            exc, self._ref_error = self._ref_error, None
            if not isinstance(exc, Exception):  # a stop signal (`Stop`, Ctrl-C): as it is
                raise exc
            raise RuntimeError(f"the reference callback failed: {exc}") from exc
        if self.c.tx_dropped:
            raise RuntimeError(f"fc_cycle dropped {self.c.tx_dropped} frames: more than "
                               f"{MAX_TX} in one call")
        return [CFrame.from_buffer_copy(self._tx[i]) for i in range(n)]

    def period(self, rx: Sequence[CFrame], timing_flags: int = 0) -> list[CFrame]:
        """fc_cycle over one period's received frames, in order: the frames to send."""
        arr = (CFrame * max(1, len(rx)))(*rx)
        return self._sent(self.lib.lib.fc_cycle(ctypes.byref(self.c), arr, len(rx),
                                                timing_flags, self._ref, None, self._tx,
                                                MAX_TX))

    def latch(self, flag: int) -> list[CFrame]:
        """A fault of the platform's supervision: latched, CTRL_STATUS out at once."""
        return self._sent(self.lib.lib.fc_cycle_latch(ctypes.byref(self.c), flag, self._tx,
                                                      MAX_TX))

    def leave(self) -> list[CFrame]:
        """Zero force for the next tick and CTRL_STATUS SAFE_STOP."""
        return self._sent(self.lib.lib.fc_cycle_leave(ctypes.byref(self.c), self._tx,
                                                      MAX_TX))

    def rearm(self) -> None:
        self.lib.lib.fc_cycle_rearm(ctypes.byref(self.c))

    @property
    def tick(self) -> int | None:
        """The newest valid FEEDBACK's tick, unwrapped (None: none yet)."""
        return self.c.tick if self.c.tick >= 0 else None

    @property
    def rx(self) -> Any:
        return self.c.rx

    @property
    def out(self) -> FcOutput:
        o = self.c.out
        return FcOutput(o.force, o.f_hat, o.s)

    @property
    def state(self) -> FcState:
        s = self.c.state
        return FcState(s.integ, tuple(s.theta), tuple(s.phase))  # type: ignore[arg-type]

    def telemetry(self) -> dict[str, float]:
        """The fixed compensator's telemetry keys from the C's words (`telemetry_of`)."""
        return telemetry_of(self.state, self.out)
