"""The drive emulator of this project's frames as a node (`plant_emulator.drives.own.DriveNode`)
on a real python-can bus in this process: receive errors (on the
own-frames profile) and its memory (item 4). Each run is under 2 s of real time."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import can
import pytest

from controller.runtime.records import read_float_columns
from plant_emulator.drives.own import BUS_FAIL_S, ROWS_KEPT, DriveConfig, DriveNode
from tests.udp_datagram import dlc10_datagram, send_datagram, udp_settings


def test_a_malformed_datagram_is_counted_and_the_drive_runs_every_tick(
        caplog: pytest.LogCaptureFixture) -> None:
    """A "frame" of DLC 10 on the udp bus (python-can raises out of recv): one rejected
    RecvError, one log line, and every tick runs; no safe torque off, exit code 0."""
    settings = udp_settings()
    bus = can.Bus(**settings)  # type: ignore[arg-type]
    node = DriveNode(bus, DriveConfig(rate_hz=200.0, duration=0.4, cmd_timeout_cycles=500))
    timer = threading.Timer(0.2, send_datagram, (settings, dlc10_datagram()))
    timer.start()
    try:
        node.run()
    finally:
        timer.join()
        bus.shutdown()
    assert node.ticks == 80 and not node.end_reason
    assert node.drive.rx.stats.rejected == {"RecvError": 1}
    lines = [r.message for r in caplog.records if "RecvError" in r.message]
    assert len(lines) == 1 and "bus receive failed: CanOperationError" in lines[0], lines
    assert node.exit_code() == 0


def test_a_bus_that_keeps_failing_ends_the_drive_with_exit_1() -> None:
    """recv raising on every call (python-can's virtual bus shut down under the node, as
    an interface that went down). Before: the next FEEDBACK's send raised out of the
    loop (a traceback). Now the drive goes to safe torque off on its command timeout,
    counts the errors (receive and send), and after BUS_FAIL_S of them ends the run
    with an end reason naming the error; exit code 1."""
    channel = f"drive-node-{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(bus, DriveConfig(rate_hz=200.0, duration=10.0, cmd_timeout_cycles=20))
    closer = threading.Timer(0.3, bus.shutdown)
    closer.start()
    t0 = time.monotonic()
    node.run()
    took = time.monotonic() - t0
    closer.join()
    # ended by the failing bus, not by its 10 s duration (no wall-clock bound: the
    # machine may be loaded; the end reason says why it ended)
    assert took < 10.0 and node.ticks < 2000
    assert node.end_reason.startswith(f"the bus failed: receive errors for {BUS_FAIL_S:g} s"
                                      ", last: CanOperationError: Cannot operate on a closed "
                                      "bus"), node.end_reason
    s = node.summary()
    assert s.end_reason == node.end_reason and s.tx.get("errors", 0) >= 1
    assert s.sto is not None and s.sto.reason == "cmd_timeout"  # force 0 before the end
    assert node.exit_code() == 1


def test_rows_are_not_retained_and_the_record_has_them_all(tmp_path: Path) -> None:
    """On the own drive (before: every row also kept in memory while
    the garbage collector is paused): 1500 ticks at 1 kHz keep only the newest
    ROWS_KEPT rows; the record on disk and the summary cover all 1500."""
    channel = f"drive-node-{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(bus, DriveConfig(rate_hz=1000.0, duration=1.5, cmd_timeout_cycles=5000))
    node.open_record(tmp_path / "drive.csv")
    try:
        node.run()
        node.finish(tmp_path / "drive.json")
    finally:
        bus.shutdown()
    assert node.ticks == 1500 and len(node.rows) == ROWS_KEPT < 1500
    assert node.rows[-1][0] == 1499
    s = node.summary()
    assert s.ticks == 1500 and s.compute_us is not None and s.compute_us.n == 1500
    assert read_float_columns(tmp_path / "drive.csv")["tick"] == [float(k)
                                                                   for k in range(1500)]


def test_a_drive_far_behind_its_schedule_holds_at_most_pending_max_commands() -> None:
    """Found by a 10-minute run at 1 kHz on a loaded machine: the drive's commands that
    arrived after their decision instant waited in a list scanned twice a tick, so the
    later the drive, the slower its tick (4 ms, 134 s behind after 4 minutes) and the
    longer the list (RSS +6 MB). Now they wait in order, at most PENDING_MAX, the oldest
    dropped and counted; the newest command in time is the one applied."""
    from controller.bus.own import frames
    from plant_emulator.drives.own import PENDING_MAX, Drive

    drive = Drive(DriveConfig(rate_hz=1000.0, duration=60.0))
    n = PENDING_MAX + 1000
    for j in range(n):
        drive.k = j  # FEEDBACK(j) sent
        cmd = frames.encode_force_command(frames.ForceCommand(0.001 * (j % 100), j % 256,
                                                              j % 16))
        drive.on_message(can.Message(arbitration_id=cmd.arbitration_id, data=cmd.data,
                                     is_extended_id=False, timestamp=1000.0 + j * 1e-3))
    assert len(drive.pending) == PENDING_MAX and drive.dropped_commands == 1000
    assert [c.tick for c in drive.pending] == list(range(1000, n))
    arrival = drive.pending[2000].arrival_ns
    force, tick, late = drive.decide(n - 1, arrival)  # in time: up to command 3000
    assert (force, tick, late) == (0.0, 3000, True) and drive.pending[0].tick == 3001
    force, tick, late = drive.decide(n - 1, drive.pending[-1].arrival_ns)
    assert tick == n - 1 and not late and not drive.pending


def test_a_full_disk_under_the_record_names_enospc_and_the_rows_read_back(
        tmp_path: Path) -> None:
    """On the own drive, on a real full filesystem (a 64 KiB tmpfs, root):
    the record stops with ENOSPC and the file named in the summary (written elsewhere),
    the drive runs every tick, the record reads back every complete row written before
    the disk filled, and the exit code is 1."""
    from controller.runtime.records import read_json
    from tests.disk_full import small_disk

    channel = f"drive-node-{time.monotonic_ns()}"
    bus = can.Bus(interface="virtual", channel=channel)
    node = DriveNode(bus, DriveConfig(rate_hz=1000.0, duration=1.5, cmd_timeout_cycles=5000))
    with small_disk(tmp_path / "disk") as disk:
        node.open_record(disk / "drive.csv")
        try:
            node.run()
            node.finish(tmp_path / "drive.json")
        finally:
            bus.shutdown()
        err = read_json(tmp_path / "drive.json")["record_error"]
        assert err == f"ENOSPC (No space left on device) writing {disk / 'drive.csv.part'}"
        back = read_float_columns(disk / "drive.csv")["tick"]
    assert node.ticks == 1500 and 0 < len(back) < 1500
    assert back == [float(k) for k in range(len(back))]
    assert node.exit_code() == 1
