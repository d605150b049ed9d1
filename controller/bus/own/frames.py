"""CAN frames of the HIL loop: typed frame dataclasses and a validating codec.

The wire format comes from the DBC (`controller.bus.own.dbc`), checked against the layout
rules this codec relies on when this module is imported. Every numeric signal is a plain
Q-format integer, so decoded floats are exact: ``to_raw`` of a decoded value gives back
the raw integer bit for bit.

Frames: FEEDBACK (drive -> controller, every tick), FORCE_CMD (controller -> drive,
every tick), DRIVE_STATUS / CTRL_STATUS (mode + fault flags), CTRL_TELEMETRY
(multiplexed, one estimate per page). Every frame ends with an E2E CRC (`controller.bus.own.crc`)
and carries a sequence counter (Alive, or Tick for FEEDBACK). Encoders fill in the CRC
and send counters modulo their width; `decode` never silently accepts a frame: each
failure raises its own `FrameError` subclass. Counter continuity is the receiver's
state (`controller.bus.own.counters`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Flag, IntEnum
from typing import Literal, NamedTuple, Protocol

from cantools.database.can import Database, Message

from controller.bus.classic import NotClassic, not_classic
from controller.bus.own.crc import frame_crc
from controller.bus.own.dbc import DB, SIGNAL_FORMATS, SignalFormat, frame_name
from controller.fixed.qformat import clamp, round_half_away

# ---------------------------------------------------------------------------- errors


class FrameError(Exception):
    """A CAN frame (or a value for one) that the codec refuses."""

    def __init__(self, arbitration_id: int | None, detail: str) -> None:
        self.arbitration_id = arbitration_id
        self.detail = detail
        super().__init__(f"{frame_name(arbitration_id)}: {detail}")


class UnknownId(FrameError):
    """Arbitration ID not in the DBC (or an extended / error frame)."""


class WrongDlc(FrameError):
    """Data length or DLC differs from the message's length in the DBC."""


class BadCrc(FrameError):
    """E2E CRC byte does not match the frame's content and data ID."""


class OutOfRange(FrameError):
    """A value outside its signal's [min, max] (decoded, or given to an encoder)."""


class ReservedBits(FrameError):
    """Bits that no signal of the message uses are not zero."""


class NotClassicCan(FrameError):
    """A CAN FD or error frame: the matrix is classic CAN data frames."""


# ------------------------------------------------------------------- quantisation


class Quantized(NamedTuple):
    raw: int
    saturated: bool  # the rounded value was outside [raw_min, raw_max] and was clamped


def quantize(fmt: SignalFormat, value: float) -> Quantized:
    """Raw integer for `value`: round half away from zero, then saturate at the range.

    This is the firmware's rule when it narrows a Q format by s bits:
    ``r = x >= 0 ? (x + h) >> s : -((-x + h) >> s)`` with ``h = 1 << (s - 1)``, then
    clamp to [raw_min, raw_max]. NaN cannot be saturated and raises `OutOfRange`.
    """
    if math.isnan(value):
        raise OutOfRange(fmt.arbitration_id, f"{fmt.name} is NaN")
    scaled = value / fmt.scale
    if math.isinf(scaled) or abs(scaled) > 2.0 * max(-fmt.raw_min, fmt.raw_max):
        return Quantized(fmt.raw_max if value > 0 else fmt.raw_min, True)  # far outside
    raw = round_half_away(scaled)
    clamped = clamp(raw, fmt.raw_min, fmt.raw_max)
    return Quantized(clamped, clamped != raw)


def to_raw(fmt: SignalFormat, value: float, *, saturate: bool = False) -> int:
    """Raw integer for `value` (see `quantize`); out of range raises unless `saturate`."""
    raw, saturated = quantize(fmt, value)
    if saturated and not saturate:
        raise OutOfRange(fmt.arbitration_id, f"{fmt.name} = {value!r} {fmt.unit} outside "
                         f"[{fmt.minimum!r}, {fmt.maximum!r}]")
    return raw


def from_raw(fmt: SignalFormat, raw: int) -> float:
    """Physical value of a raw integer (exact); out-of-range raw raises `OutOfRange`."""
    if not fmt.raw_min <= raw <= fmt.raw_max:
        raise OutOfRange(fmt.arbitration_id, f"{fmt.name} raw {raw} outside "
                         f"[{fmt.raw_min}, {fmt.raw_max}]")
    return raw * fmt.scale


# ------------------------------------------------------------ frame dataclasses

Node = Literal["DRIVE", "CONTROLLER"]


class Mode(IntEnum):
    """Node mode (DBC VAL_ table of Mode); SAFE_STOP = safe stop / STO."""

    INIT = 0
    RUN = 1
    FAULT = 2
    SAFE_STOP = 3


class Fault(Flag):
    """Fault flags of the STATUS frames; bit i is signal Flt_<Name> at start bit 8 + i."""

    CMD_TIMEOUT = 1 << 0
    FEEDBACK_STALE = 1 << 1
    CRC_ERROR = 1 << 2
    COUNTER_ERROR = 1 << 3
    DLC_ERROR = 1 << 4
    RANGE_ERROR = 1 << 5
    LIMIT_POSITION = 1 << 6
    LIMIT_VELOCITY = 1 << 7
    LIMIT_FORCE = 1 << 8
    CMD_STALE = 1 << 9
    DEADLINE_MISS = 1 << 10
    PEER_FAULT = 1 << 11


class TelemetryItem(IntEnum):
    """Page (multiplexer value) of CTRL_TELEMETRY."""

    B_HAT = 0
    ALPHA0_HAT = 1
    ALPHA1_HAT = 2
    F_HAT = 3


@dataclass(frozen=True)
class Feedback:
    """FEEDBACK: axis state at plant tick k (tick sent mod 256; it is the frame counter)."""

    position: float  # m
    velocity: float  # m/s
    tick: int


@dataclass(frozen=True)
class ForceCommand:
    """FORCE_CMD: force computed from FEEDBACK `tick`; `alive` counts commands sent."""

    force: float  # N
    tick: int
    alive: int


@dataclass(frozen=True)
class Status:
    """DRIVE_STATUS (source DRIVE) or CTRL_STATUS (source CONTROLLER)."""

    source: Node
    mode: Mode
    faults: Fault
    tick: int
    alive: int


@dataclass(frozen=True)
class TelemetryPage:
    """One CTRL_TELEMETRY frame: one estimate of the snapshot taken at `tick`."""

    item: TelemetryItem
    value: float
    tick: int
    alive: int


@dataclass(frozen=True)
class Telemetry:
    """Snapshot of the adaptive law at `tick`; sent as one TelemetryPage per item."""

    b_hat: float  # N s/m
    alpha0_hat: float  # N
    alpha1_hat: float  # N
    f_hat: float  # N
    tick: int


AnyFrame = Feedback | ForceCommand | Status | TelemetryPage


class Frame(NamedTuple):
    arbitration_id: int
    data: bytes


# ------------------------------------------------------ layout rules (import time)

_STATUS_BY_NODE: dict[str, str] = {"DRIVE": "DRIVE_STATUS", "CONTROLLER": "CTRL_STATUS"}
_TELEMETRY = "CTRL_TELEMETRY"
_FAULT_START = 8


def counter_signal(message: Message) -> str:
    """A message's sequence counter: Alive, or Tick where one frame is sent per tick."""
    names = {s.name for s in message.signals}
    return "Alive" if "Alive" in names else "Tick"


def _camel(upper_snake: str) -> str:
    return "".join(part.capitalize() for part in upper_snake.split("_"))


def _fault_signal(flag: Fault) -> str:
    return f"Flt_{_camel(flag.name or '')}"


def _check_layout(db: Database) -> None:
    """Fail loudly if the DBC breaks a rule this codec relies on."""
    low_bytes = [m.frame_id & 0xFF for m in db.messages]
    if len(set(low_bytes)) != len(low_bytes):
        raise ValueError("frame IDs must have distinct low bytes (the CRC's data ID)")
    for m in db.messages:
        crc = SIGNAL_FORMATS.get((m.name, "Crc"))
        if m.is_extended_frame or m.length != 8 or crc is None or crc.mask != 0xFF << 56:
            raise ValueError(f"{m.name}: need 11-bit ID, DLC 8 and Crc in byte 7")
        if (m.name, counter_signal(m)) not in SIGNAL_FORMATS:
            raise ValueError(f"{m.name}: no Alive/Tick counter signal")
    expected_flags = {_fault_signal(f): _FAULT_START + i for i, f in enumerate(Fault)}
    if any(f.value != 1 << i for i, f in enumerate(Fault)):
        raise ValueError("frames.Fault values must be 1 << i in declaration order")
    for name in _STATUS_BY_NODE.values():
        msg = db.get_message_by_name(name)
        if dict(msg.get_signal_by_name("Mode").choices or {}) != {m.value: m.name for m in Mode}:
            raise ValueError(f"{name}.Mode VAL_ table differs from frames.Mode")
        flags = {s.name: s.start for s in msg.signals if s.name.startswith("Flt_")}
        if flags != expected_flags:
            raise ValueError(f"{name}: Flt_* signals differ from frames.Fault")
        for flag in Fault:
            choices = msg.get_signal_by_name(_fault_signal(flag)).choices or {}
            if {k: str(v) for k, v in dict(choices).items()} != {0: "ok",
                                                                 1: (flag.name or "").lower()}:
                raise ValueError(f"{name}.{_fault_signal(flag)}: VAL_ table must be "
                                 f"0 \"ok\" 1 \"{(flag.name or '').lower()}\"")
    for attribute, value in (("BusType", "CAN"), ("Baudrate", 1_000_000)):
        if db.dbc is None or attribute not in db.dbc.attributes or \
                db.dbc.attributes[attribute].value != value:
            raise ValueError(f"the DBC must declare {attribute} = {value!r}")
    page = db.get_message_by_name(_TELEMETRY).get_signal_by_name("Page")
    if dict(page.choices or {}) != {t.value: t.name for t in TelemetryItem}:
        raise ValueError(f"{_TELEMETRY}.Page VAL_ table differs from frames.TelemetryItem")


_check_layout(DB)

FEEDBACK_ID: int = DB.get_message_by_name("FEEDBACK").frame_id
FORCE_CMD_ID: int = DB.get_message_by_name("FORCE_CMD").frame_id
DRIVE_STATUS_ID: int = DB.get_message_by_name("DRIVE_STATUS").frame_id
CTRL_STATUS_ID: int = DB.get_message_by_name("CTRL_STATUS").frame_id
TELEMETRY_ID: int = DB.get_message_by_name(_TELEMETRY).frame_id

_PAGE_SIGNAL: dict[TelemetryItem, str] = {
    TelemetryItem(s.multiplexer_ids[0]): s.name
    for s in DB.get_message_by_name(_TELEMETRY).signals if s.multiplexer_ids
}


def _used_mask(message: Message, page: int | None = None) -> int:
    mask = 0
    for s in message.signals:
        if not s.multiplexer_ids or page in s.multiplexer_ids:
            mask |= SIGNAL_FORMATS[(message.name, s.name)].mask
    return mask


# ------------------------------------------------------- precompiled layouts

class _Field(NamedTuple):
    """One signal's place in the frame (read as a little-endian integer)."""

    name: str
    start: int
    bits: int
    signed: bool
    raw_min: int
    raw_max: int
    width_mask: int


@dataclass(frozen=True)
class _Layout:
    """A message's signals, compiled from the DBC at import: encoding and decoding are
    integer shifts and masks (about 2 us a frame instead of cantools' generic 7-10 us);
    the DBC stays the one source (tests check them equal to cantools' on every frame)."""

    frame_id: int
    length: int
    fields: tuple[_Field, ...]  # every signal (multiplexed ones included)
    by_page: dict[int | None, tuple[_Field, ...]]  # the signals present on a page
    used: dict[int | None, int]  # mask of the bits in use, per page


def _layout(message: Message) -> _Layout:
    def field(sig_name: str) -> _Field:
        f = SIGNAL_FORMATS[(message.name, sig_name)]
        return _Field(f.name, f.start, f.bits, f.signed, f.raw_min, f.raw_max,
                      (1 << f.bits) - 1)

    fields = tuple(field(s.name) for s in message.signals)
    pages: set[int | None] = {None}
    for sig in message.signals:
        pages.update(sig.multiplexer_ids or ())
    by_page = {page: tuple(field(s.name) for s in message.signals
                           if not s.multiplexer_ids or page in s.multiplexer_ids)
               for page in pages}
    return _Layout(message.frame_id, message.length, fields, by_page,
                   {page: _used_mask(message, page) for page in pages})


_LAYOUTS: dict[str, _Layout] = {m.name: _layout(m) for m in DB.messages}
_LAYOUT_BY_ID: dict[int, tuple[str, _Layout]] = {lay.frame_id: (name, lay)
                                                 for name, lay in _LAYOUTS.items()}


def _pack(layout: _Layout, raw: dict[str, int]) -> bytearray:
    """The frame's bytes with `raw` signal values (each checked against its range; absent
    ones are 0)."""
    value = 0
    for f in layout.fields:
        r = raw.get(f.name, 0)
        if not f.raw_min <= r <= f.raw_max:
            raise OutOfRange(layout.frame_id, f"{f.name} raw {r} outside "
                             f"[{f.raw_min}, {f.raw_max}]")
        value |= (r & f.width_mask) << f.start
    return bytearray(value.to_bytes(layout.length, "little"))


def _unpack(fields: tuple[_Field, ...], value: int) -> dict[str, int]:
    out = {}
    for f in fields:
        r = (value >> f.start) & f.width_mask
        if f.signed and r >> (f.bits - 1):
            r -= 1 << f.bits
        out[f.name] = r
    return out


# ------------------------------------------------------------------------ encode


def _encode(message_name: str, raw: dict[str, int]) -> Frame:
    """Encode raw values (the precompiled layout); counters wrap modulo their width, CRC
    last."""
    layout = _LAYOUTS[message_name]
    for name in ("Tick", "Alive"):
        r = raw.get(name, 0)
        if isinstance(r, bool) or not isinstance(r, int):
            raise OutOfRange(layout.frame_id, f"{name} must be an integer, got {r!r}")
    values = {name: r % (1 << SIGNAL_FORMATS[(message_name, name)].bits)
              if name in ("Tick", "Alive") else r for name, r in raw.items()}
    data = _pack(layout, values)
    data[7] = frame_crc(layout.frame_id, data)
    return Frame(layout.frame_id, bytes(data))


def encode_feedback(fb: Feedback, *, saturate: bool = False) -> Frame:
    """FEEDBACK frame; out-of-range position/velocity raise `OutOfRange` unless `saturate`."""
    fmt = SIGNAL_FORMATS
    return _encode("FEEDBACK", {
        "Position": to_raw(fmt[("FEEDBACK", "Position")], fb.position, saturate=saturate),
        "Velocity": to_raw(fmt[("FEEDBACK", "Velocity")], fb.velocity, saturate=saturate),
        "Tick": fb.tick,
    })


def encode_force_command(cmd: ForceCommand, *, saturate: bool = False) -> Frame:
    """FORCE_CMD frame; an out-of-range force raises `OutOfRange` unless `saturate`."""
    force = to_raw(SIGNAL_FORMATS[("FORCE_CMD", "Force")], cmd.force, saturate=saturate)
    return _encode("FORCE_CMD", {"Force": force, "Tick": cmd.tick, "Alive": cmd.alive})


def encode_status(status: Status) -> Frame:
    """DRIVE_STATUS or CTRL_STATUS frame, by `status.source`."""
    name = _STATUS_BY_NODE[status.source]
    mode = int(status.mode)
    from_raw(SIGNAL_FORMATS[(name, "Mode")], mode)  # range check
    raw = {"Mode": mode, "Tick": status.tick, "Alive": status.alive}
    for flag in Fault:
        raw[_fault_signal(flag)] = int(flag in status.faults)
    return _encode(name, raw)


def encode_telemetry_page(page: TelemetryPage, *, saturate: bool = False) -> Frame:
    """One CTRL_TELEMETRY frame (page `page.item`)."""
    signal = _PAGE_SIGNAL[page.item]
    value = to_raw(SIGNAL_FORMATS[(_TELEMETRY, signal)], page.value, saturate=saturate)
    return _encode(_TELEMETRY, {"Page": page.item.value, signal: value,
                                "Tick": page.tick, "Alive": page.alive})


def telemetry_pages(t: Telemetry, alive: int) -> list[TelemetryPage]:
    """The pages of a snapshot in page order; page i carries alive counter `alive + i`."""
    values = (t.b_hat, t.alpha0_hat, t.alpha1_hat, t.f_hat)
    return [TelemetryPage(item, v, t.tick, alive + i)
            for i, (item, v) in enumerate(zip(TelemetryItem, values, strict=True))]


# ------------------------------------------------------------------------ decode


def message_of(arbitration_id: int) -> Message:
    try:
        return DB.get_message_by_frame_id(arbitration_id)
    except KeyError:
        raise UnknownId(arbitration_id, "arbitration ID not in the DBC") from None


def decode(arbitration_id: int, data: bytes, dlc: int | None = None, *,
           is_extended: bool = False) -> AnyFrame:
    """Validate and decode one received frame.

    Checks, in order: known standard ID (`UnknownId`), length and DLC (`WrongDlc`),
    CRC (`BadCrc`), multiplexer page and every raw value against its signal's range
    (`OutOfRange`), unused bits zero (`ReservedBits`). Counter continuity is the
    receiver's state: feed the result to an `AliveChecker`.
    """
    if is_extended:
        raise UnknownId(arbitration_id, "extended (29-bit) ID; the matrix uses 11-bit IDs")
    try:
        name, layout = _LAYOUT_BY_ID[arbitration_id]
    except KeyError:
        raise UnknownId(arbitration_id, "arbitration ID not in the DBC") from None
    data = bytes(data)
    if len(data) != layout.length or (dlc is not None and dlc != len(data)):
        raise WrongDlc(arbitration_id, f"got {len(data)} data bytes, DLC {dlc}; "
                       f"expected {layout.length}")
    expected = frame_crc(arbitration_id, data)
    if data[7] != expected:
        raise BadCrc(arbitration_id, f"CRC byte 0x{data[7]:02X}, computed 0x{expected:02X}")
    value = int.from_bytes(data, "little")
    page = None
    if len(layout.by_page) > 1:
        fmt = SIGNAL_FORMATS[(name, "Page")]
        page = fmt.extract(data)
        from_raw(fmt, page)  # an unknown page is OutOfRange
    stray = value & ~layout.used[page]
    if stray:
        raise ReservedBits(arbitration_id, f"reserved bits set: mask 0x{stray:016X}")
    raw = _unpack(layout.by_page[page], value)
    raw.pop("Crc", None)
    values = {sig: from_raw(SIGNAL_FORMATS[(name, sig)], r) for sig, r in raw.items()}
    return _build(name, values)


def _build(name: str, v: dict[str, float]) -> AnyFrame:
    if name == "FEEDBACK":
        return Feedback(v["Position"], v["Velocity"], int(v["Tick"]))
    if name == "FORCE_CMD":
        return ForceCommand(v["Force"], int(v["Tick"]), int(v["Alive"]))
    if name == _TELEMETRY:
        item = TelemetryItem(int(v["Page"]))
        return TelemetryPage(item, v[_PAGE_SIGNAL[item]], int(v["Tick"]), int(v["Alive"]))
    faults = Fault(0)
    for flag in Fault:
        if v[_fault_signal(flag)]:
            faults |= flag
    source: Node = "DRIVE" if name == "DRIVE_STATUS" else "CONTROLLER"
    return Status(source, Mode(int(v["Mode"])), faults, int(v["Tick"]), int(v["Alive"]))


class CanMessage(Protocol):
    """The parts of a `can.Message` that `decode_can` reads."""

    arbitration_id: int
    data: bytes | bytearray
    dlc: int
    is_extended_id: bool
    is_remote_frame: bool
    is_error_frame: bool
    is_fd: bool


def decode_can(msg: CanMessage) -> AnyFrame:
    """`decode` a python-can message: CAN FD and error frames raise `NotClassicCan` (an FD
    frame with 8 data bytes is no FEEDBACK, however it looks), remote frames `WrongDlc`."""
    kind = not_classic(msg)  # a 29-bit identifier: `decode` names it (UnknownId)
    if kind is NotClassic.ERROR:
        raise NotClassicCan(msg.arbitration_id, kind.value)
    if kind is NotClassic.FD:
        raise NotClassicCan(msg.arbitration_id, f"{kind.value}; the matrix is classic CAN")
    data = b"" if msg.is_remote_frame else bytes(msg.data)
    return decode(msg.arbitration_id, data, msg.dlc, is_extended=msg.is_extended_id)
