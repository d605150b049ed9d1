"""The live injector's pacing by the loop's own cycles (`inject_live`, `CycleWatch`), on
python-can's in-process virtual bus: the same frames on the bus give the same rounds at
the same cycles, however fast they come."""

from __future__ import annotations

import can
import pytest

from controller.bench.fault_injector import (
    CycleWatch,
    Injector,
    InjectorLagged,
    feedback,
    inject_live,
)
from controller.bus.canopen import cob

NODE = 5


def _buses(channel: str, own: bool = False) -> tuple[can.BusABC, can.BusABC]:
    """(the loop's bus, the injector's), both on one virtual channel."""
    return (can.Bus(interface="virtual", channel=channel),
            can.Bus(interface="virtual", channel=channel, receive_own_messages=own))


def _feed(bus: can.BusABC, n: int) -> None:
    for k in range(n):
        f = feedback(0.001 * k, 0.0, k)
        bus.send(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                             is_extended_id=False))


def test_rounds_follow_the_cycles_not_the_clock() -> None:
    loop, bus = _buses("inj-rounds")
    try:
        _feed(loop, 100)  # all at once: as fast as a bus goes
        inj = inject_live(bus, ["crc-feedback", "flood"], 10, 1.0, start=50, every=5)
        assert [s.kind for s in inj.sent] == (["crc-feedback"] + ["flood"] * 8) * 10
        # round 9 came after cycle 96; the rest is still queued for the injector
        rest = 0
        while bus.recv(0.0) is not None:
            rest += 1
        assert rest == 100 - 96
    finally:
        loop.shutdown()
        bus.shutdown()


def test_a_loop_that_stops_is_named_with_what_was_sent() -> None:
    loop, bus = _buses("inj-lag")
    try:
        _feed(loop, 60)  # rounds after cycles 51 and 56; the third needs cycle 61
        inj = Injector(bus)
        with pytest.raises(InjectorLagged, match="after 60 cycles: 2 of 10 rounds"):
            inject_live(bus, ["unknown"], 10, 0.2, start=50, every=5, inj=inj)
        assert len(inj.sent) == 2
    finally:
        loop.shutdown()
        bus.shutdown()


def test_the_injectors_own_frames_do_not_count_as_cycles() -> None:
    """A bus that echoes (udp_multicast does) gives back the injected FEEDBACKs (a CRC
    fault and an out-of-range one, 8 bytes like a real one) and a short one."""
    loop, bus = _buses("inj-echo", own=True)
    try:
        _feed(loop, 30)
        inj = inject_live(bus, ["crc-feedback", "range-feedback", "dlc-feedback"], 5, 0.2,
                          start=0, every=5)
        assert len(inj.sent) == 15  # rounds after cycles 1, 6, 11, 16, 21 of the loop's 30
    finally:
        loop.shutdown()
        bus.shutdown()


def test_cia402_cycles_are_the_drives_tpdo1_in_operation_enabled() -> None:
    watch = CycleWatch(can.Bus(interface="virtual", channel="inj-402"), NODE)
    try:
        def tpdo1(word: int, size: int = 6) -> can.Message:
            return can.Message(arbitration_id=cob.tpdo_id(1, NODE), is_extended_id=False,
                               data=word.to_bytes(2, "little") + bytes(size - 2))

        assert not watch.is_cycle(tpdo1(0x0233))  # SWITCHED ON: still walking
        assert watch.is_cycle(tpdo1(0x0237))  # OPERATION ENABLED
        assert not watch.is_cycle(tpdo1(0x0237, 5))  # another length: not the drive's
        assert not watch.is_cycle(can.Message(arbitration_id=cob.tpdo_id(1, NODE + 1),
                                              data=bytes([0x37, 0x02, 0, 0, 0, 0])))
    finally:
        watch.bus.shutdown()
