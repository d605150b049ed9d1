"""CANopen communication objects: COB-IDs, NMT, SYNC, EMCY, heartbeat."""

from __future__ import annotations

import pytest

from controller.bus.canopen import cob


def test_predefined_connection_set() -> None:
    assert [cob.tpdo_id(n, 5) for n in (1, 2, 3, 4)] == [0x185, 0x285, 0x385, 0x485]
    assert [cob.rpdo_id(n, 5) for n in (1, 2)] == [0x205, 0x305]
    assert cob.emcy_id(5) == 0x85 and cob.heartbeat_id(127) == 0x77F
    with pytest.raises(ValueError, match=r"1\.\.127"):
        cob.tpdo_id(1, 0)


def test_nmt_sync_heartbeat_emcy_round_trip_and_refusals() -> None:
    assert cob.decode_nmt(cob.nmt_frame(cob.NmtCommand.START, 5)) == (cob.NmtCommand.START, 5)
    with pytest.raises(cob.CobError):
        cob.decode_nmt(b"\x03\x05")
    with pytest.raises(cob.CobError):
        cob.decode_nmt(b"\x01")
    assert cob.decode_sync(b"") is None and cob.decode_sync(cob.sync_data(240)) == 240
    for bad in (b"\x00", b"\xf1", b"\x01\x02"):
        with pytest.raises(cob.CobError):
            cob.decode_sync(bad)
    assert cob.decode_heartbeat(cob.heartbeat_data(cob.NmtState.OPERATIONAL, True)) is \
        cob.NmtState.OPERATIONAL
    with pytest.raises(cob.CobError):
        cob.decode_heartbeat(b"\x06")
    e = cob.Emcy(0x8250, 0x11, b"\x01\x02")
    assert len(e.encode()) == 8 and cob.Emcy.decode(e.encode()) == cob.Emcy(0x8250, 0x11,
                                                                            b"\x01\x02\0\0\0")
    with pytest.raises(cob.CobError):
        cob.Emcy.decode(b"\0" * 7)
