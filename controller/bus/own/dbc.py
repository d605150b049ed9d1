"""The DBC of the friction-hil CAN matrix: loaded once, strictly, and read into signal
formats (`SIGNAL_FORMATS`), message names and the frame schedule's attributes.

`dbc/friction_hil.dbc` is the single source of the wire format: IDs, layouts, scalings,
ranges, cycle times and phases. Every numeric signal is a plain Q-format integer
(power-of-two scale, zero offset), so decoded floats are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Signal

DBC_NAME = "friction_hil.dbc"


def data_file(name: str) -> Path:
    """A wire-definition file (DBC, EDS): package data ``controller/dbc/`` when installed,
    else ``<repo>/dbc/``."""
    package = Path(__file__).resolve().parents[2]  # controller/ (this file: controller/bus/own/)
    candidates = (package / "dbc" / name, package.parent / "dbc" / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{name} not found in {' or '.join(str(c.parent) for c in candidates)}")


def dbc_path() -> Path:
    """The DBC: package data (``controller/dbc/``) when installed, else ``<repo>/dbc/``."""
    return data_file(DBC_NAME)


def load_database(path: Path | None = None) -> Database:
    """Load the DBC with cantools' strict checks (no overlapping / out-of-frame signals)."""
    db = cantools.database.load_file(path or dbc_path(), database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


DB: Database = load_database()

# ----------------------------------------------------------------- signal formats


@dataclass(frozen=True)
class SignalFormat:
    """Wire format of one signal, read from the DBC: raw = round(value / scale)."""

    message: str
    name: str
    arbitration_id: int
    start: int
    bits: int
    signed: bool
    scale: float
    raw_min: int
    raw_max: int
    unit: str

    @property
    def frac_bits(self) -> int:
        """Fraction bits n of the Q format (scale = 2**-n)."""
        return -(math.frexp(self.scale)[1] - 1)

    @property
    def minimum(self) -> float:
        return self.raw_min * self.scale

    @property
    def maximum(self) -> float:
        return self.raw_max * self.scale

    @property
    def mask(self) -> int:
        """Bits of the signal in the frame read as a little-endian integer."""
        return ((1 << self.bits) - 1) << self.start

    def extract(self, data: bytes) -> int:
        """Raw (sign-extended) value of the signal in `data`."""
        raw = (int.from_bytes(data, "little") >> self.start) & ((1 << self.bits) - 1)
        if self.signed and raw >> (self.bits - 1):
            raw -= 1 << self.bits
        return raw


def _signal_format(message: Message, signal: Signal) -> SignalFormat:
    where = f"{message.name}.{signal.name}"
    scale, offset = float(signal.scale), float(signal.offset)
    if signal.byte_order != "little_endian" or offset != 0.0 or math.frexp(scale)[0] != 0.5:
        raise ValueError(f"{where}: signals must be Intel with power-of-two scale, offset 0")
    lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    bounds = []
    for limit, default in ((signal.minimum, lo), (signal.maximum, hi)):
        raw = default if limit is None else limit / scale
        if raw != int(raw) or not lo <= raw <= hi:
            raise ValueError(f"{where}: limit {limit} is not a raw integer in [{lo}, {hi}]")
        bounds.append(int(raw))
    return SignalFormat(message.name, signal.name, message.frame_id, signal.start,
                        signal.length, signal.is_signed, scale, bounds[0], bounds[1],
                        signal.unit or "")


SIGNAL_FORMATS: dict[tuple[str, str], SignalFormat] = {
    (m.name, s.name): _signal_format(m, s) for m in DB.messages for s in m.signals
}


def signal_format(message: str, signal: str) -> SignalFormat:
    """Format of `signal` in `message` (e.g. ``signal_format("FEEDBACK", "Velocity")``)."""
    return SIGNAL_FORMATS[(message, signal)]



def frame_name(arbitration_id: int | None) -> str:
    """``NAME (0xID)`` of a DBC frame, ``0xID`` for others, ``frame`` for None."""
    if arbitration_id is None:
        return "frame"
    try:
        return f"{DB.get_message_by_frame_id(arbitration_id).name} (0x{arbitration_id:03X})"
    except KeyError:
        return f"0x{arbitration_id:03X}"
