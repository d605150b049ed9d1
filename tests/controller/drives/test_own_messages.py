"""What this project's drive profile (controller.drives.own) says about its drive: the
DRIVE_STATUS frame's 8-bit tick is named as such, apart from the controller's tick
(`at tick 4330 ... at its tick 234`)."""

from __future__ import annotations

import time

import can

from controller.bus.own import frames
from controller.drives.own import OwnDrive


def test_a_drive_fault_names_the_drives_8_bit_frame_tick() -> None:
    with can.Bus(interface="virtual", channel="own-messages", receive_own_messages=False) as bus:
        drive = OwnDrive(bus, 1_000_000)
        frame = frames.encode_status(frames.Status("DRIVE", frames.Mode.SAFE_STOP,
                                                   frames.Fault(0), 234, 0))
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False, timestamp=time.time())
        assert drive.on_frame(msg, time.monotonic_ns()) is None
        reason = drive.take_peer_fault()
    assert reason is not None and "the drive's 8-bit frame tick 234" in reason
    assert "its tick" not in reason

