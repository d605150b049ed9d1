"""The classic-frame check every receive side shares (`controller.bus.classic`)."""

from __future__ import annotations

import can
import pytest

from controller.bus.classic import NotClassic, not_classic


@pytest.mark.parametrize(("kw", "kind"), [
    ({}, None),
    ({"is_error_frame": True, "is_fd": True}, NotClassic.ERROR),  # the error frame first
    ({"is_fd": True, "is_extended_id": True}, NotClassic.FD),
    ({"is_extended_id": True, "is_remote_frame": True}, NotClassic.EXTENDED),
    ({"is_remote_frame": True}, NotClassic.REMOTE),
])
def test_what_is_not_a_classic_11_bit_data_frame_is_named(
        kw: dict[str, bool], kind: NotClassic | None) -> None:
    msg = can.Message(arbitration_id=0x123, data=b"" if kw.get("is_remote_frame") else b"\1",
                      **{"is_extended_id": False, **kw})
    assert not_classic(msg) is kind
