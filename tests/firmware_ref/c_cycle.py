"""The C frame layer (firmware_ref/fc_cycle.h) from Python with ctypes, for the tests:
struct declarations (sizes checked against the library), python-can messages <-> C
frames, and the receiver's verdict names (those of controller/bus/frames.py)."""

from __future__ import annotations

import ctypes
import runpy
from typing import Any

import can

from controller.fixed.c_step import FIRMWARE_DIR, CStep
from controller.node import Limits

_GEN = runpy.run_path(str(FIRMWARE_DIR / "gen_frame_vectors.py"))

_U8, _U32, _I32 = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_int32

#: fc_rx_verdict_t in order: None = accepted, "own" = ignored (own ID), else the reason
VERDICTS: tuple[str | None, ...] = (None, "own", "UnknownId", "NotClassicCan", "WrongDlc",
                                    "BadCrc", "ReservedBits", "OutOfRange", "Repeated",
                                    "Older")
FC_CAN_EXTENDED, FC_CAN_REMOTE, FC_CAN_ERROR, FC_CAN_FD = 1, 2, 4, 8


class CFrame(ctypes.Structure):
    _fields_ = [("id", _U32), ("dlc", _U8), ("len", _U8), ("flags", _U8),
                ("data", _U8 * 8)]


class CRx(ctypes.Structure):
    _fields_ = [("has_last", _U8 * 2), ("last", _U8 * 2), ("flags", _U32),
                ("received", _U32), ("accepted", _U32), ("ignored_own", _U32),
                ("lost", _U32), ("skips", _U32), ("rejected", _U32 * len(VERDICTS))]


class CRxInfo(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("seq", ctypes.c_int), ("lost", _U32),
                ("advance", _U32), ("position", _I32), ("velocity", _I32), ("tick", _U32),
                ("mode", _U32), ("faults", _U32), ("alive", _U32)]


class CLimits(ctypes.Structure):
    _fields_ = [("x_min", _I32), ("x_max", _I32), ("v_max", _I32), ("u_max", _I32),
                ("stale_cycles", _I32)]


REF_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, _I32, ctypes.c_void_p)


class CCycleLib:
    """libfc.so's frame layer (the step's library, loaded by `CStep`)."""

    def __init__(self, step: CStep) -> None:
        self.step = step
        lib = self.lib = step.lib
        for name, cls in (("can_frame", CFrame), ("rx", CRx), ("rx_info", CRxInfo),
                          ("limits", CLimits)):
            fn = getattr(lib, f"fcx_sizeof_{name}")
            fn.restype = ctypes.c_size_t
            if fn() != ctypes.sizeof(cls):
                raise RuntimeError(f"sizeof {name}: {fn()} in C, {ctypes.sizeof(cls)} here")
        lib.fcx_sizeof_cycle.restype = ctypes.c_size_t
        self.cycle_size = lib.fcx_sizeof_cycle()
        lib.fc_rx_init.argtypes = [ctypes.POINTER(CRx)]
        lib.fc_rx_frame.argtypes = [ctypes.POINTER(CRx), ctypes.POINTER(CFrame),
                                    ctypes.POINTER(CRxInfo)]
        lib.fc_rx_frame.restype = ctypes.c_int
        lib.fc_rx_take_flags.argtypes = [ctypes.POINTER(CRx)]
        lib.fc_rx_take_flags.restype = _U32
        lib.fc_crc8_j1850.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.fc_crc8_j1850.restype = _U8
        lib.fc_cycle_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p,
                                      ctypes.POINTER(CLimits)]
        lib.fc_cycle.argtypes = [ctypes.c_void_p, ctypes.POINTER(CFrame), ctypes.c_int, _U32,
                                 REF_FN, ctypes.c_void_p, ctypes.POINTER(CFrame),
                                 ctypes.c_int]
        lib.fc_cycle.restype = ctypes.c_int


def to_c(msg: can.Message) -> CFrame:
    """A python-can message as the C receiver gets it (first 8 data bytes)."""
    f = CFrame()
    f.id = msg.arbitration_id
    f.dlc = msg.dlc & 0xFF
    data = bytes(msg.data or b"")
    f.len = min(len(data), 8)
    f.flags = ((FC_CAN_EXTENDED if msg.is_extended_id else 0)
               | (FC_CAN_REMOTE if msg.is_remote_frame else 0)
               | (FC_CAN_ERROR if msg.is_error_frame else 0)
               | (FC_CAN_FD if msg.is_fd else 0))
    for i, b in enumerate(data[:8]):
        f.data[i] = b
    return f


def frame_bytes(f: CFrame) -> tuple[int, bytes]:
    return f.id, bytes(f.data[: f.len])


def c_limits(lim: Limits, stale_cycles: int) -> Any:
    """controller.node.Limits as the C cycle's inclusive wire-word limits (exact; the
    conversion of firmware_ref/gen_frame_vectors.py)."""
    return CLimits(*_GEN["limit_words"](lim, stale_cycles))
