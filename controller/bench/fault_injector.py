"""Fault injection on the HIL bus: the frames a node must reject or react to.

Frame builders (pure): `corrupt_crc`, `truncate` (wrong DLC), `unknown_id_frame`,
`out_of_range_feedback` / `out_of_range_force` (the most negative raw pattern, which the
DBC reserves: senders saturate, receivers reject), `reserved_bits` (an unused bit set),
all with a correct CRC unless the CRC is the fault. Counter faults (skipped, repeated)
and feedback that stops are sequences, played by the HIL tests' impersonating nodes
(``tests/hil/fakes.py``). Every frame goes out through an `Injector`, which keeps the list
of what it sent (to check that the frame log holds all of it).

``python -m controller inject --bus-config bus.conf --fault crc-feedback --fault flood ...``
(`inject_live`) injects the non-sequence classes into a running loop from a third process,
paced by the loop's cycles, and writes the frames it sent to ``--sent FILE`` (CSV: t_ns,
id, hex data, kind).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can

from controller.bus.own import dbc, frames
from controller.bus.own.crc import frame_crc
from controller.bus.own.frames import Frame
from controller.runtime.records import atomic_write_text, read_csv, write_csv
from controller.runtime.timing import now_ns

#: IDs that the DBC does not define ("foreign" traffic).
FOREIGN_BASE = 0x700
LIVE_FAULTS = ("crc-feedback", "crc-force", "dlc-feedback", "dlc-force", "unknown",
               "range-feedback", "range-force", "reserved-force", "flood")
#: The CANopen classes (``--drive cia402``), against drive node `node_id`: an RPDO1 or a
#: TPDO1 of the wrong length (the drive faults with EMCY 0x8210; the master rejects and
#: counts), SYNC with a malformed counter, an unknown NMT command, a malformed SDO
#: request (the drive answers with an abort), and a flood of foreign high-priority IDs
#: 0x060..0x07F (outside CANopen's predefined connection set).
CIA402_FAULTS = ("rpdo-dlc", "tpdo-dlc", "sync-bad", "nmt-bad", "sdo-bad", "canopen-flood")
CANOPEN_FOREIGN_BASE = 0x060


# ------------------------------------------------------------------ frame builders


def raw_frame(message: str, raw: dict[str, int]) -> Frame:
    """Pack raw signal values bit by bit (no range checks) and append a correct CRC."""
    value = 0
    for name, r in raw.items():
        fmt = dbc.signal_format(message, name)
        value |= (r & ((1 << fmt.bits) - 1)) << fmt.start
    fid = dbc.DB.get_message_by_name(message).frame_id
    data = bytearray(value.to_bytes(8, "little"))
    data[7] = frame_crc(fid, data)
    return Frame(fid, bytes(data))


def with_crc(frame: Frame) -> Frame:
    data = bytearray(frame.data)
    data[7] = frame_crc(frame.arbitration_id, data)
    return Frame(frame.arbitration_id, bytes(data))


def corrupt_crc(frame: Frame) -> Frame:
    """The same frame with a wrong CRC byte."""
    data = bytearray(frame.data)
    data[7] ^= 0x5A
    return Frame(frame.arbitration_id, bytes(data))


def truncate(frame: Frame, length: int = 7) -> Frame:
    """The frame with a wrong DLC (first `length` bytes)."""
    return Frame(frame.arbitration_id, frame.data[:length])


def unknown_id_frame(i: int = 0) -> Frame:
    """A standard frame whose ID is not in the DBC."""
    fid = FOREIGN_BASE + (i % 0xF0)
    assert fid not in {m.frame_id for m in dbc.DB.messages}
    return Frame(fid, bytes([i & 0xFF, 0xDE, 0xAD, 0xBE, 0xEF, 0, 0, 0]))


def out_of_range_feedback(tick: int) -> Frame:
    """FEEDBACK with Position = -2^23 raw (outside the signal's range), CRC correct."""
    lo = -(1 << (dbc.signal_format("FEEDBACK", "Position").bits - 1))
    return raw_frame("FEEDBACK", {"Position": lo, "Velocity": 0, "Tick": tick % 256})


def out_of_range_force(tick: int, alive: int) -> Frame:
    """FORCE_CMD with Force = -2^31 raw (outside the signal's range), CRC correct."""
    lo = -(1 << (dbc.signal_format("FORCE_CMD", "Force").bits - 1))
    return raw_frame("FORCE_CMD", {"Force": lo, "Tick": tick % 256, "Alive": alive % 16})


def reserved_bits(frame: Frame, bit: int = 32) -> Frame:
    """The frame with reserved bit `bit` set (FORCE_CMD: bits 32..39), CRC recomputed."""
    data = bytearray(frame.data)
    data[bit // 8] |= 1 << (bit % 8)
    return with_crc(Frame(frame.arbitration_id, bytes(data)))


def feedback(x: float, v: float, tick: int) -> Frame:
    return frames.encode_feedback(frames.Feedback(x, v, tick % 256), saturate=True)


def force_command(u: float, tick: int, alive: int) -> Frame:
    return frames.encode_force_command(frames.ForceCommand(u, tick % 256, alive % 16),
                                       saturate=True)


# ------------------------------------------------------------------ sending


@dataclass(frozen=True)
class Sent:
    t_ns: int
    arbitration_id: int
    data: bytes
    kind: str


@dataclass
class Injector:
    """Sends frames on a bus and remembers each one."""

    bus: can.BusABC
    sent: list[Sent] = field(default_factory=list)

    def send(self, frame: Frame, kind: str) -> None:
        self.bus.send(can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                                  is_extended_id=False))
        self.sent.append(Sent(now_ns(), frame.arbitration_id, bytes(frame.data), kind))

    def write(self, path: Path) -> None:
        write_csv(path, SENT_COLUMNS, ((s.t_ns, s.arbitration_id, s.data.hex(), s.kind)
                                       for s in self.sent))


SENT_COLUMNS = ("t_ns", "arbitration_id", "data", "kind")


def read_sent(path: Path) -> list[Sent]:
    header, rows = read_csv(path)
    if tuple(header) != SENT_COLUMNS:
        raise ValueError(f"{path}: not an injector record (header {header})")
    return [Sent(int(t), int(i), bytes.fromhex(d), k) for t, i, d, k in rows]


# ------------------------------------------------------------------ live injection


def live_frames(kind: str, i: int) -> list[tuple[Frame, str]]:
    """Frames of one non-sequence fault class for a running loop (all rejected by CRC,
    DLC, ID, range or reserved bits before any counter check, so the loop's own counter
    streams stay intact)."""
    bogus = 77.0  # N: recognisable if it were ever applied
    if kind == "crc-feedback":
        return [(corrupt_crc(feedback(1.5, 0.5, i)), kind)]
    if kind == "crc-force":
        return [(corrupt_crc(force_command(bogus, i, i)), kind)]
    if kind == "dlc-feedback":
        return [(truncate(feedback(1.5, 0.5, i), 6), kind)]
    if kind == "dlc-force":
        return [(truncate(force_command(bogus, i, i), 7), kind)]
    if kind == "unknown":
        return [(unknown_id_frame(i), kind)]
    if kind == "range-feedback":
        return [(out_of_range_feedback(i), kind)]
    if kind == "range-force":
        return [(out_of_range_force(i, i), kind)]
    if kind == "reserved-force":
        return [(reserved_bits(force_command(bogus, i, i)), kind)]
    if kind == "flood":
        return [(unknown_id_frame(i * 8 + j), kind) for j in range(8)]
    raise ValueError(f"unknown fault {kind!r}; known: {', '.join(LIVE_FAULTS)}")


def cia402_frames(kind: str, i: int, node_id: int) -> list[tuple[Frame, str]]:
    """Frames of one CANopen fault class (`CIA402_FAULTS`) against drive `node_id`."""
    from controller.bus.canopen import cob  # the CANopen side only

    if kind == "rpdo-dlc":
        return [(Frame(cob.rpdo_id(1, node_id), bytes([0x0F, 0x00, 0x10])), kind)]
    if kind == "tpdo-dlc":
        return [(Frame(cob.tpdo_id(1, node_id), bytes([0x37, 0x02, 0, 0, 0])), kind)]
    if kind == "sync-bad":
        return [(Frame(cob.SYNC_ID, bytes([0xF7, i & 0xFF])), kind)]
    if kind == "nmt-bad":
        return [(Frame(cob.NMT_ID, bytes([0x7E, node_id])), kind)]
    if kind == "sdo-bad":  # command specifier 7: reserved
        return [(Frame(cob.SDO_RX_BASE + node_id, bytes([0xE0, 0x41, 0x60, 0, 0, 0, 0, 0])),
                 kind)]
    if kind == "canopen-flood":
        return [(Frame(CANOPEN_FOREIGN_BASE + (i * 8 + j) % 0x20, bytes([i & 0xFF, j])), kind)
                for j in range(8)]
    raise ValueError(f"unknown CANopen fault {kind!r}; known: {', '.join(CIA402_FAULTS)}")


#: Loop cycles from the first one the injector sees to its first round, and between rounds.
START_CYCLES, EVERY_CYCLES = 50, 5


class InjectorLagged(RuntimeError):
    """The loop stopped sending before every round was injected."""


@dataclass
class CycleWatch:
    """Counts the loop's cycles on the bus: a FEEDBACK, or with `node_id` a TPDO1 of the
    drive in OPERATION ENABLED (its first mapped object the statusword, as the EDS maps
    it), of the length the first one had; frames whose data the injector sent itself (a
    bus may echo them) never count."""

    bus: can.BusABC
    node_id: int | None = None
    mine: set[bytes] = field(default_factory=set)
    length: int | None = None
    seen: int = 0

    def __post_init__(self) -> None:
        if self.node_id is None:
            self._running, self._enabled = frames.FEEDBACK_ID, None
        else:
            from controller.bus.canopen import cia402, cob  # the CANopen side only

            self._running = cob.tpdo_id(1, self.node_id)
            self._enabled = lambda word: cia402.state_of(word) \
                is cia402.State.OPERATION_ENABLED

    def is_cycle(self, msg: can.Message) -> bool:
        if msg.arbitration_id != self._running or bytes(msg.data) in self.mine \
                or self.length not in (None, msg.dlc):
            return False
        if self._enabled is not None and not self._enabled(
                int.from_bytes(msg.data[:2], "little")):
            return False
        self.length = msg.dlc
        return True

    def wait(self, timeout_s: float) -> bool:
        """The next cycle within `timeout_s` seconds (False if none came)."""
        end = time.monotonic() + timeout_s
        while True:
            msg = self.bus.recv(max(0.0, min(0.1, end - time.monotonic())))
            if msg is not None and self.is_cycle(msg):
                self.seen += 1
                return True
            if time.monotonic() >= end:
                return False


def inject_live(bus: can.BusABC, kinds: Sequence[str], count: int, wait_cycle_s: float,
                start: int = START_CYCLES, every: int = EVERY_CYCLES,
                ready: Path | None = None, node_id: int | None = None,
                inj: Injector | None = None) -> Injector:
    """Send `count` rounds of every fault class in `kinds` into a running loop, paced by
    the loop's own cycles (`CycleWatch`), not by the clock: round i right after cycle
    ``start + i * every``, so a lockstep run gets every round at the same cycles whatever
    the machine's speed (paced by the clock, a fast machine ended a 1000-cycle lockstep
    run before half the rounds were sent). Waits up to `wait_cycle_s` for each cycle;
    `InjectorLagged` if none comes (`inj` then holds what was sent)."""
    inj = inj if inj is not None else Injector(bus)
    if ready is not None:
        atomic_write_text(ready, "ready\n")
    watch = CycleWatch(bus, node_id)
    for i in range(count):
        while watch.seen <= start + i * every:
            if not watch.wait(wait_cycle_s):
                raise InjectorLagged(f"no loop cycle for {wait_cycle_s:g} s after "
                                     f"{watch.seen} cycles: {i} of {count} rounds injected")
        for kind in kinds:
            made = live_frames(kind, i) if node_id is None else cia402_frames(kind, i, node_id)
            for frame, k in made:
                watch.mine.add(bytes(frame.data))
                inj.send(frame, k)
    return inj
