"""CAN matrix (dbc/friction_hil.dbc): the DBC read back, the frame codec and the CRC."""

from __future__ import annotations

import math
import struct

import can
import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.bus.own import dbc, frames
from controller.bus.own.crc import CHECK, crc8_j1850, frame_crc
from controller.bus.own.dbc import signal_format
from controller.bus.own.frames import (
    BadCrc,
    Fault,
    Feedback,
    ForceCommand,
    FrameError,
    Mode,
    OutOfRange,
    ReservedBits,
    Status,
    Telemetry,
    TelemetryItem,
    TelemetryPage,
    UnknownId,
    WrongDlc,
    decode,
    encode_feedback,
    encode_force_command,
    encode_status,
    encode_telemetry_page,
    from_raw,
    quantize,
    to_raw,
)

NUMERIC = [f for f in dbc.SIGNAL_FORMATS.values() if f.scale != 1.0]
POS = signal_format("FEEDBACK", "Position")
VEL = signal_format("FEEDBACK", "Velocity")
FORCE = signal_format("FORCE_CMD", "Force")
THETA = signal_format("CTRL_TELEMETRY", "BHat")
FHAT = signal_format("CTRL_TELEMETRY", "FHat")


def in_range(fmt: dbc.SignalFormat) -> st.SearchStrategy[float]:
    return st.floats(fmt.minimum, fmt.maximum, allow_nan=False)


def raw_value(fmt: dbc.SignalFormat) -> st.SearchStrategy[float]:
    """Values exactly on the wire grid."""
    return st.integers(fmt.raw_min, fmt.raw_max).map(lambda r: r * fmt.scale)


def with_crc(arbitration_id: int, payload: bytes) -> bytes:
    """A frame with a valid CRC around arbitrary bytes 0..6."""
    return payload + bytes((frame_crc(arbitration_id, payload),))


# ------------------------------------------------------------------------- the DBC


def test_dbc_loads_strict_with_nodes_comments_choices_and_ranges() -> None:
    db = cantools.database.load_file(dbc.dbc_path(), strict=True)
    assert {n.name for n in db.nodes} == {"DRIVE", "CONTROLLER"}
    for m in db.messages:
        assert m.comment and m.length == 8 and not m.is_extended_frame, m.name
        assert m.frame_id < 0x800 and m.senders and m.cycle_time
        for s in m.signals:
            assert s.comment and s.byte_order == "little_endian", (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
            assert s.offset == 0 and math.frexp(s.scale)[0] == 0.5, (m.name, s.name)
    for name in ("DRIVE_STATUS", "CTRL_STATUS"):
        mode = db.get_message_by_name(name).get_signal_by_name("Mode")
        assert dict(mode.choices) == {0: "INIT", 1: "RUN", 2: "FAULT", 3: "SAFE_STOP"}


def test_loop_frames_have_the_lowest_ids_and_distinct_data_ids() -> None:
    ids = sorted((m.frame_id, m.name) for m in dbc.DB.messages)
    assert [name for _, name in ids[:2]] == ["FEEDBACK", "FORCE_CMD"]
    low = [i & 0xFF for i, _ in ids]
    assert len(set(low)) == len(low)


def test_feedback_layout_is_the_documented_little_endian_packing() -> None:
    fb = Feedback(position=-1.5, velocity=3 * VEL.scale, tick=0x1AB)
    _, data = encode_feedback(fb)
    pos = int(-1.5 / POS.scale) & 0xFFFFFF
    expected = struct.pack("<I", pos)[:3] + struct.pack("<I", 3)[:3] + bytes((0xAB,))
    assert data[:7] == expected
    assert data[7] == crc8_j1850(bytes((frames.FEEDBACK_ID,)) + expected)


def test_formats_read_back_from_the_dbc() -> None:
    assert (POS.bits, POS.frac_bits, POS.raw_max) == (24, 21, 2**23 - 1)
    assert (VEL.bits, VEL.frac_bits, VEL.raw_min) == (24, 21, -(2**23 - 1))
    assert (FORCE.bits, FORCE.frac_bits) == (32, 16)
    assert (THETA.bits, THETA.frac_bits, FHAT.frac_bits) == (32, 24, 16)
    assert VEL.scale <= 1e-6 and POS.scale < 1e-6 and POS.maximum > 3.99


# --------------------------------------------------------------------------- CRC


def _crc_bitwise(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_j1850_check_value() -> None:
    assert crc8_j1850(b"123456789") == CHECK == 0x4B
    assert crc8_j1850(b"") == 0x00


@given(st.binary(max_size=16))
def test_crc8_table_matches_bitwise_definition(data: bytes) -> None:
    assert crc8_j1850(data) == _crc_bitwise(data)


def test_frame_crc_covers_data_id_and_bytes_0_to_6_only() -> None:
    payload = bytes(range(1, 8))
    assert frame_crc(0x080, payload + b"\x99") == crc8_j1850(b"\x80" + payload)
    assert frame_crc(0x080, payload) != frame_crc(0x081, payload)


# -------------------------------------------------------------------- round trips


@given(in_range(POS), in_range(VEL), st.integers(0, 10**6))
def test_feedback_round_trip_within_half_lsb(x: float, v: float, k: int) -> None:
    arb, data = encode_feedback(Feedback(x, v, k))
    fb = decode(arb, data, 8)
    assert arb == frames.FEEDBACK_ID and isinstance(fb, Feedback)
    assert abs(fb.position - x) <= POS.scale / 2 and abs(fb.velocity - v) <= VEL.scale / 2
    assert fb.tick == k % 256


@given(raw_value(POS), raw_value(VEL), st.integers(0, 255))
def test_feedback_round_trip_is_exact_on_the_grid(x: float, v: float, k: int) -> None:
    assert decode(*encode_feedback(Feedback(x, v, k))) == Feedback(x, v, k)


@given(in_range(FORCE), st.integers(0, 255), st.integers(0, 15))
def test_force_command_round_trip(u: float, k: int, alive: int) -> None:
    cmd = decode(*encode_force_command(ForceCommand(u, k, alive)))
    assert isinstance(cmd, ForceCommand) and (cmd.tick, cmd.alive) == (k, alive)
    assert abs(cmd.force - u) <= FORCE.scale / 2


@given(st.sampled_from(["DRIVE", "CONTROLLER"]), st.sampled_from(list(Mode)),
       st.integers(0, 2 ** len(Fault) - 1), st.integers(0, 255), st.integers(0, 15))
def test_status_round_trip(source: frames.Node, mode: Mode, bits: int, k: int, alive: int) -> None:
    status = Status(source, mode, Fault(bits), k, alive)
    arb, data = encode_status(status)
    assert arb == (frames.DRIVE_STATUS_ID if source == "DRIVE" else frames.CTRL_STATUS_ID)
    assert decode(arb, data) == status


@given(raw_value(THETA), raw_value(THETA), raw_value(THETA), raw_value(FHAT),
       st.integers(0, 255), st.integers(0, 15))
def test_telemetry_round_trip_through_pages(b: float, a0: float, a1: float, f: float,
                                            k: int, alive: int) -> None:
    snapshot = Telemetry(b, a0, a1, f, k)
    pages = [TelemetryPage(p.item, p.value, p.tick, (alive + p.item.value) % 16)
             for p in frames.telemetry_pages(snapshot, 0)]
    decoded = [decode(*encode_telemetry_page(p)) for p in pages]
    assert decoded == pages
    assert [p.item for p in decoded] == list(TelemetryItem)
    assert tuple(p.value for p in decoded) == (b, a0, a1, f)


# ------------------------------------------------------------ quantisation helpers


@pytest.mark.parametrize("fmt", NUMERIC, ids=lambda f: f"{f.message}.{f.name}")
@given(data=st.data())
def test_quantisation_error_is_at_most_half_an_lsb(fmt: dbc.SignalFormat,
                                                   data: st.DataObject) -> None:
    x = data.draw(in_range(fmt))
    assert abs(from_raw(fmt, to_raw(fmt, x)) - x) <= fmt.scale / 2


@given(st.integers(-(2**23 - 2), 2**23 - 2))
def test_rounding_is_half_away_from_zero(n: int) -> None:
    half = (n + 0.5) * POS.scale  # exact: n + 0.5 has 24 significant bits
    assert to_raw(POS, half) == (n + 1 if n >= 0 else n)
    assert to_raw(POS, -half) == -to_raw(POS, half)
    below = math.nextafter(half, -math.inf) if n >= 0 else math.nextafter(half, math.inf)
    assert to_raw(POS, below) == (n if n >= 0 else n + 1)


def test_rounding_examples() -> None:
    s = POS.scale
    assert [to_raw(POS, k * s) for k in (0.5, 1.5, 2.5, -0.5, -2.5)] == [1, 2, 3, -1, -3]
    assert to_raw(POS, math.nextafter(0.5, 0) * s) == 0


def test_saturation_is_explicit() -> None:
    with pytest.raises(OutOfRange, match=r"FEEDBACK \(0x010\).*Position"):
        to_raw(POS, 4.0)
    assert to_raw(POS, 4.0, saturate=True) == POS.raw_max
    assert quantize(POS, -1e9) == (POS.raw_min, True)
    assert quantize(POS, math.inf) == (POS.raw_max, True)
    assert quantize(POS, POS.maximum + 0.49 * POS.scale) == (POS.raw_max, False)
    with pytest.raises(OutOfRange, match="NaN"):
        to_raw(POS, math.nan, saturate=True)
    with pytest.raises(OutOfRange):
        from_raw(POS, -(2**23))


def test_encoders_refuse_or_saturate_out_of_range_values() -> None:
    with pytest.raises(OutOfRange, match="Velocity"):
        encode_feedback(Feedback(0.0, -5.0, 0))
    fb = decode(*encode_feedback(Feedback(9.0, -5.0, 0), saturate=True))
    assert fb == Feedback(POS.maximum, VEL.minimum, 0)
    with pytest.raises(OutOfRange, match="Force"):
        encode_force_command(ForceCommand(1e6, 0, 0))
    with pytest.raises(OutOfRange, match="Mode"):
        encode_status(Status("DRIVE", 7, Fault(0), 0, 0))  # type: ignore[arg-type]
    with pytest.raises(OutOfRange, match="BHat"):
        encode_telemetry_page(TelemetryPage(TelemetryItem.B_HAT, 200.0, 0, 0))


# -------------------------------------------------------------- failure classes


def _good_command() -> tuple[int, bytes]:
    return encode_force_command(ForceCommand(2.5, 10, 3))


def test_corrupted_crc_byte_is_bad_crc() -> None:
    arb, data = _good_command()
    bad = data[:7] + bytes((data[7] ^ 0x01,))
    with pytest.raises(BadCrc, match=r"FORCE_CMD \(0x011\).*CRC byte"):
        decode(arb, bad)


@given(st.integers(0, 63))
def test_any_single_bit_flip_is_bad_crc(bit: int) -> None:
    arb, data = _good_command()
    flipped = (int.from_bytes(data, "little") ^ (1 << bit)).to_bytes(8, "little")
    with pytest.raises(BadCrc):
        decode(arb, flipped)


def test_frame_sent_under_another_id_is_bad_crc() -> None:
    _, data = encode_status(Status("DRIVE", Mode.RUN, Fault(0), 1, 1))
    with pytest.raises(BadCrc):
        decode(frames.CTRL_STATUS_ID, data)


@pytest.mark.parametrize("length", [0, 7, 9])
def test_wrong_length_is_wrong_dlc(length: int) -> None:
    arb, data = _good_command()
    with pytest.raises(WrongDlc, match="FORCE_CMD"):
        decode(arb, (data + b"\x00")[:length])


def test_dlc_disagreeing_with_data_is_wrong_dlc() -> None:
    arb, data = _good_command()
    with pytest.raises(WrongDlc):
        decode(arb, data, dlc=7)


def test_unknown_and_extended_ids() -> None:
    arb, data = _good_command()
    with pytest.raises(UnknownId, match="0x7FF"):
        decode(0x7FF, data)
    with pytest.raises(UnknownId, match="extended"):
        decode(arb, data, is_extended=True)


@pytest.mark.parametrize(("arb", "payload", "signal"), [
    (frames.FEEDBACK_ID, b"\x00\x00\x80" + bytes(4), "Position"),  # raw -2^23
    (frames.FEEDBACK_ID, bytes(3) + b"\x00\x00\x80" + b"\x00", "Velocity"),
    (frames.FORCE_CMD_ID, b"\x00\x00\x00\x80" + bytes(3), "Force"),  # raw -2^31
    (frames.DRIVE_STATUS_ID, b"\x05" + bytes(6), "Mode"),
    (frames.TELEMETRY_ID, bytes(4) + b"\x07" + bytes(2), "Page"),
])
def test_value_outside_min_max_is_out_of_range(arb: int, payload: bytes, signal: str) -> None:
    with pytest.raises(OutOfRange, match=signal):
        decode(arb, with_crc(arb, payload))


def test_reserved_bits_set_are_rejected() -> None:
    arb, data = _good_command()
    tampered = bytearray(data)
    tampered[4] |= 0x01  # bit 32: reserved in FORCE_CMD
    with pytest.raises(ReservedBits, match="FORCE_CMD"):
        decode(arb, with_crc(arb, bytes(tampered[:7])))


def test_every_failure_is_a_frame_error_with_the_id() -> None:
    arb, data = _good_command()
    with pytest.raises(FrameError) as info:
        decode(arb, data[:7] + bytes((data[7] ^ 0xFF,)))
    assert info.value.arbitration_id == arb


def test_decode_can_message() -> None:
    arb, data = _good_command()
    msg = can.Message(arbitration_id=arb, data=data, is_extended_id=False)
    assert frames.decode_can(msg) == ForceCommand(2.5, 10, 3)
    with pytest.raises(WrongDlc):
        frames.decode_can(can.Message(arbitration_id=arb, is_remote_frame=True, dlc=8,
                                      is_extended_id=False))
    with pytest.raises(UnknownId):
        frames.decode_can(can.Message(arbitration_id=arb, data=data, is_extended_id=True))


# ---------------------------------------------------------------- alive counters


# ------------------------------------------------------ codec edges (hardening probe)


def test_can_fd_and_error_frames_are_not_classic_can() -> None:
    """An FD frame with 8 valid bytes is still refused: the matrix is classic CAN."""
    arb, data = _good_command()
    with pytest.raises(frames.NotClassicCan, match="CAN FD"):
        frames.decode_can(can.Message(arbitration_id=arb, data=data, is_fd=True,
                                      is_extended_id=False))
    with pytest.raises(frames.NotClassicCan, match="error frame"):
        frames.decode_can(can.Message(arbitration_id=arb, is_error_frame=True,
                                      is_extended_id=False))


@given(st.floats(1e10, 1.7e308), st.sampled_from([1.0, -1.0]))
def test_huge_finite_values_saturate_or_raise_the_codecs_own_error(mag: float,
                                                                   sign: float) -> None:
    value = sign * mag
    frame = encode_feedback(Feedback(value, value, 1), saturate=True)
    fb = decode(*frame)
    assert isinstance(fb, Feedback)
    assert fb.position == (POS.maximum if sign > 0 else POS.minimum)
    with pytest.raises(OutOfRange):
        encode_force_command(ForceCommand(value, 1, 1))


@pytest.mark.parametrize("tick", [math.nan, 1.5, None, True])
def test_a_counter_that_is_not_an_integer_is_out_of_range(tick: object) -> None:
    with pytest.raises(OutOfRange, match="Tick must be an integer"):
        encode_feedback(Feedback(0.0, 0.0, tick), saturate=True)  # type: ignore[arg-type]


# ------------------------------------------- the precompiled layouts against cantools

from hypothesis import given as _given  # noqa: E402
from hypothesis import settings as _settings  # noqa: E402
from hypothesis import strategies as _st  # noqa: E402

from controller.bus.own.crc import frame_crc as _crc  # noqa: E402
from controller.bus.own.dbc import DB as _DB  # noqa: E402


def _cantools_decode(arbitration_id: int, data: bytes) -> dict[str, int]:
    raw = _DB.get_message_by_frame_id(arbitration_id).decode(data, decode_choices=False,
                                                            scaling=False)
    return {k: int(v) for k, v in raw.items() if k != "Crc"}


@_settings(max_examples=3000, deadline=None)
@_given(_st.sampled_from([m.frame_id for m in _DB.messages]), _st.binary(min_size=7,
                                                                          max_size=7))
def test_precompiled_decode_equals_cantools_on_any_frame(arbitration_id: int,
                                                         body: bytes) -> None:
    """Random payloads with a correct CRC: what the precompiled layout accepts decodes to
    the values cantools reads from the same bytes."""
    data = body + bytes([_crc(arbitration_id, body + b"\0")])
    try:
        got = frames.decode(arbitration_id, data)
    except (frames.OutOfRange, frames.ReservedBits):
        return
    name = _DB.get_message_by_frame_id(arbitration_id).name
    raw = _cantools_decode(arbitration_id, data)
    expected = frames._build(name, {k: frames.from_raw(frames.SIGNAL_FORMATS[(name, k)], r)
                                    for k, r in raw.items()})
    assert got == expected


@_settings(max_examples=2000, deadline=None)
@_given(_st.floats(-4.5, 4.5), _st.floats(-4.5, 4.5), _st.integers(0, 10**6),
        _st.floats(-4e4, 4e4), _st.integers(0, 10**6))
def test_precompiled_encode_equals_cantools(x: float, v: float, tick: int, u: float,
                                            alive: int) -> None:
    fb = frames.encode_feedback(frames.Feedback(x, v, tick), saturate=True)
    cmd = frames.encode_force_command(frames.ForceCommand(u, tick, alive), saturate=True)
    for frame in (fb, cmd):
        message = _DB.get_message_by_frame_id(frame.arbitration_id)
        raw = _cantools_decode(frame.arbitration_id, frame.data)
        reference = bytearray(message.encode({**raw, "Crc": 0}, scaling=False, strict=True))
        reference[7] = _crc(frame.arbitration_id, reference)
        assert bytes(reference) == frame.data
