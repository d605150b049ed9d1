"""The controller node (controller/node.py): what its process loads, its pure parts; the
node on a bus is in tests/hil."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("plant_emulator", "matplotlib", "scipy")
PROBE = """
import json, runpy, sys, time
t0 = time.perf_counter()
sys.argv = ["controller", "run", "--interface", "virtual", "--channel", "node-import",
            "--ignore-config", "--task", "ramp", "--duration", "60", "--controller",
            "adaptive", *sys.argv[1:],
            "--idle-exit", "0.2"]
try:
    runpy.run_module("controller", run_name="__main__")
except SystemExit as exc:
    rc = exc.code
else:
    rc = 0
print(json.dumps({"rc": rc, "loaded": sorted(m for m in sys.modules
                                            if m.split(".")[0] in HEAVY)}))
""".replace("HEAVY", repr(HEAVY))


@pytest.mark.parametrize("extra", [[], ["--arith", "fixed", "--pe", "0.01@2"],
                                   ["--arith", "fixed", "--lockstep", "--c-cycle"]])
def test_the_node_entry_point_loads_no_plant_scipy_or_matplotlib(extra: list[str]) -> None:
    """``python -m controller run`` in a fresh interpreter, until it exits idle: none of
    the plant emulator, scipy or matplotlib is in sys.modules. (It exits 1, "ran but
    faulted": no FEEDBACK came on the empty bus.)"""
    res = subprocess.run([sys.executable, "-c", PROBE, *extra], capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out == {"rc": 1, "loaded": []}, res.stderr
    assert "no valid FEEDBACK received" in res.stderr


@pytest.mark.parametrize(("argv", "message"), [
    (["--set", "plant.sigma0=2e5"], "unknown scope 'plant'"),
    (["--variant", "v0_plus10"], "unrecognized arguments: --variant"),
])
def test_the_node_has_no_plant_options(argv: list[str], message: str) -> None:
    res = subprocess.run([sys.executable, "-m", "controller", "run", "--interface", "virtual",
                          "--task", "ramp", *argv], capture_output=True, text=True,
                         timeout=120, check=False)
    assert res.returncode == 2 and message in res.stderr, res.stderr


# ------------------------------------------------------------ the node on a virtual bus

import itertools  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import can  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from controller.bus.own import frames  # noqa: E402
from controller.fixed.registry import ControlSpec  # noqa: E402
from controller.node import ControllerNode, NodeConfig  # noqa: E402
from controller.runtime.process import Stop  # noqa: E402

_CHANNELS = itertools.count()
PERIOD_NS = 1_000_000


class Wire:
    """A ControllerNode on python-can's in-process virtual bus, and a probe on it."""

    def __init__(self, **cfg: object) -> None:
        channel = f"node-test-{next(_CHANNELS)}"
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.probe = can.Bus(interface="virtual", channel=channel)
        spec = ControlSpec("ramp", "pid", 1000.0)
        self.node = ControllerNode(self.bus, NodeConfig(spec, **cfg))  # type: ignore[arg-type]
        self.t0 = 0

    def close(self) -> None:
        self.bus.shutdown()
        self.probe.shutdown()

    def feedback(self, tick: int, at: int, x: float = 0.0) -> None:
        frame = frames.encode_feedback(frames.Feedback(x, 0.0, tick % 256))
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False)
        self.node.on_message(msg, self.t0 + at * PERIOD_NS)

    def status(self, mode: frames.Mode, tick: int = 0) -> None:
        frame = frames.encode_status(frames.Status("DRIVE", mode, frames.Fault(0), tick,
                                                   self.node.rx.stats.received % 16))
        self.node.on_message(can.Message(arbitration_id=frame.arbitration_id,
                                         data=frame.data, is_extended_id=False), 0)

    def sent(self) -> list[frames.AnyFrame]:
        out = []
        msg = self.probe.recv(0.05)
        while msg is not None:
            out.append(frames.decode_can(msg))
            msg = self.probe.recv(0.0)
        return out


@st.composite
def delivered_ticks(draw: st.DrawFn) -> list[int]:
    """The drive's ticks as they arrive: in order with skips (up to 20 lost frames), with
    duplicates, replays of a frame up to 127 ticks behind the newest and adjacent swaps;
    across the 8-bit wrap. (128 or more behind is, on an 8-bit counter, a frame ahead.)"""
    start = draw(st.integers(0, 600))
    steps = draw(st.lists(st.integers(1, 21), min_size=20, max_size=120))
    true = list(itertools.accumulate(steps, initial=start))
    out: list[int] = []
    swappable = False  # the last frame delivered is the previous tick, sent once
    for t in true:
        op = draw(st.sampled_from(["plain", "plain", "dup", "replay", "swap"]))
        if op == "swap" and swappable:
            out.insert(len(out) - 1, t)  # this tick overtakes the previous one
            swappable = False
            continue
        out.append(t)
        swappable = op in ("plain", "swap")
        if op == "dup":
            out.append(t)
        elif op == "replay":
            newest = max(out)
            older = [u for u in out if newest - 127 <= u < newest]
            if older:
                out.append(draw(st.sampled_from(older)))
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(delivered_ticks())
def test_the_controllers_tick_is_always_the_drives(ticks: list[int]) -> None:
    """Late, replayed, duplicated, reordered FEEDBACK is rejected and counted, never taken
    for a jump forward: every command echoes the tick of the newest frame, and the
    controller's tick is the drive's (the probe that found it: ticks 0..101, then 100 made
    the tick jump 256 forward and the reference with it)."""
    w = Wire()
    offset = ticks[0] - ticks[0] % 256  # the node starts from the residue it first sees
    try:
        newest, rejected = None, 0
        for i, t in enumerate(ticks):
            w.feedback(t, at=i)
            if newest is None or t > newest:
                newest = t
            else:
                rejected += 1
            assert w.node.tick == newest - offset
        commands = [f for f in w.sent() if isinstance(f, frames.ForceCommand)]
        accepted = [t for i, t in enumerate(ticks) if t > max(ticks[:i], default=-1)]
        assert [c.tick for c in commands] == [t % 256 for t in accepted]
        assert w.node.rx.stats.rejected_total == rejected
        assert w.node.cycles == len(accepted)
    finally:
        w.close()


def test_a_replayed_frame_does_not_move_the_reference() -> None:
    """The probe's sequence: ticks 0..101, then 100 again."""
    w = Wire()
    try:
        for k in range(102):
            w.feedback(k, at=k)
        row = w.node.rows[-1]
        w.feedback(100, at=102)
        w.feedback(102, at=103)
        assert w.node.tick == 102 and w.node.cycles == 103
        assert w.node.rows[-1][0] == 102 and w.node.rows[-2] is row
        assert w.node.rx.stats.rejected == {"Older": 1}
    finally:
        w.close()


def test_after_a_long_silence_the_wall_clock_gives_the_tick() -> None:
    """300 periods without FEEDBACK (its 8-bit tick is ambiguous then): the tick is the
    one the wall clock expects, not 300 - 256."""
    w = Wire(stale_cycles=10)
    try:
        for k in range(10):
            w.feedback(k, at=k)
        w.feedback(309, at=309)
        assert w.node.tick == 309
    finally:
        w.close()


STAMP_RES_NS = 1000  # a float of CLOCK_REALTIME seconds resolves ~0.24 us today


def _stamped(w: Wire, arbitration_id: int, data: bytes, arrived_ns: int | None
             ) -> can.Message:
    """A frame as the bus gives it: its kernel stamp (CLOCK_REALTIME seconds) says it
    arrived at `arrived_ns` on the node's clock (None: no stamp)."""
    stamp = 0.0 if arrived_ns is None else (arrived_ns + w.node.clock.offset_ns) / 1e9
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False,
                       timestamp=stamp)


@pytest.mark.parametrize(("stamped", "latched"), [(True, False), (False, True)])
def test_staleness_is_judged_by_when_a_frame_arrived_not_when_it_was_read(
        stamped: bool, latched: bool) -> None:
    """FEEDBACK(0) arrives and is read at 1 s; a foreign frame arrives 1 ms later, but
    the node reads it only 60 ms later (its process was held: CI32, 12-24), with a stale
    window of 10 periods (10 ms). By its kernel stamp the bus was not silent for 10 ms:
    no fault. Without a stamp the read time is all there is: FEEDBACK_STALE."""
    w = Wire(stale_cycles=10)
    t = 1_000_000_000
    try:
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, 0))
        w.node.on_message(_stamped(w, fb.arbitration_id, fb.data, t), t)
        assert abs(w.node.last_valid_ns - t) < STAMP_RES_NS
        read = t + 60 * PERIOD_NS
        arrived = w.node.on_message(
            _stamped(w, 0x700, b"\0" * 8, t + PERIOD_NS if stamped else None), read)
        w.node._on_timer(read, arrived)
        assert abs(arrived - (t + PERIOD_NS if stamped else read)) < STAMP_RES_NS
        assert bool(w.node.latched) is latched
        if latched:
            assert w.node.fault_events[0].reason.startswith(
                "no valid FEEDBACK for 60.0 ms (> 10 cycles / 10.0 ms)")
    finally:
        w.close()


def test_a_frames_arrival_stays_between_the_last_feedback_and_its_read() -> None:
    """The kernel stamp is believed only where it can be true: not after the frame was
    read, not before the FEEDBACK it queued behind, and at most ARRIVAL_TRUST_NS before
    it was read (a wall-clock step since the node's clock map)."""
    from controller.node import ARRIVAL_TRUST_NS

    w = Wire(stale_cycles=10)
    t = 5_000_000_000
    try:
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, 0))
        w.node.on_message(_stamped(w, fb.arbitration_id, fb.data, t), t)
        read = t + 3 * ARRIVAL_TRUST_NS

        def arrival(stamp: int | None) -> int:
            return w.node.arrival_ns(_stamped(w, 0x700, b"", stamp), read)

        assert arrival(read + 10**9) == read  # a stamp from the future: read time
        assert arrival(t - 1) == read - ARRIVAL_TRUST_NS  # too old: the trust bound
        assert abs(arrival(read - 5000) - (read - 5000)) < STAMP_RES_NS
        assert arrival(None) == read
        w.node.last_valid_ns = read - 100_000
        assert arrival(read - 200_000) == read - 100_000  # not before the FEEDBACK ahead
    finally:
        w.close()


def test_a_pause_after_an_empty_wait_is_not_taken_for_silence_on_the_bus() -> None:
    """After FEEDBACK(0) a wait for a frame ends empty (at the latest at the stale
    deadline, 10 periods of 1 ms); before the node reads the clock its process is held
    for 30 periods, and FEEDBACK(1..30) queue meanwhile. The socket was empty only until
    the wait's end, and that is when staleness is judged: no fault, every FEEDBACK taken.
    Judged at the read after the pause, it latched FEEDBACK_STALE ("for 40.6 ms"). (The
    hold stays well under the 128 periods after which the tick is resynchronised.)"""
    w = Wire(ticks=31, stale_cycles=10, idle_exit=5.0)
    recv, sent, held = w.bus.recv, [], []

    def feedback(k: int) -> can.Message:
        frame = frames.encode_feedback(frames.Feedback(0.0, 0.0, k))
        return can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                           is_extended_id=False)

    def held_after_an_empty_wait(timeout: float | None = None) -> can.Message | None:
        if not sent:  # FEEDBACK(0) when the node first waits (not queued before run)
            sent.append(0)
            w.probe.send(feedback(0))
        msg = recv(timeout)
        if msg is None and w.node.tick == 0 and not held:
            held.append(timeout)
            for k in range(1, 31):
                w.probe.send(feedback(k))
            time.sleep(30 * PERIOD_NS / 1e9)  # the process held: a write blocked, ...
        return msg

    w.bus.recv = held_after_an_empty_wait  # type: ignore[method-assign]
    try:
        w.node.run()
        assert len(held) == 1
        assert w.node.fault_events == [], w.node.fault_events
        assert [r[0] for r in w.node.rows] == list(range(31))
    finally:
        w.close()


def test_the_drives_safe_stop_latches_a_fault_with_the_law_frozen() -> None:
    w = Wire()
    try:
        for k in range(20):
            w.feedback(k, at=k, x=-0.01)
        w.status(frames.Mode.RUN)
        assert not w.node.latched
        integral = w.node.law.controller.integral  # type: ignore[attr-defined]
        w.status(frames.Mode.SAFE_STOP, tick=20)
        assert w.node.latched is frames.Fault.PEER_FAULT and w.node.mode is frames.Mode.FAULT
        for k in range(20, 40):
            w.feedback(k, at=k, x=-0.01)
        assert w.node.law.controller.integral == integral  # type: ignore[attr-defined]
        commands = [f for f in w.sent() if isinstance(f, frames.ForceCommand)]
        assert all(c.force == 0.0 for c in commands[20:]) and commands[19].force != 0.0
        w.node.rearm()
        assert w.node.law.controller.integral == 0.0  # type: ignore[attr-defined]
        w.feedback(40, at=40, x=-0.01)
        assert not w.node.latched
        w.status(frames.Mode.FAULT, tick=40)  # the cause is still there: latched again
        assert w.node.latched is frames.Fault.PEER_FAULT
        events = [(e.fault, e.tick) for e in w.node.fault_events]
        assert events == [("PEER_FAULT", 19), ("PEER_FAULT", 40)]
    finally:
        w.close()


def _final(w: Wire) -> tuple[frames.ForceCommand, frames.Status]:
    sent = w.sent()
    cmd = [f for f in sent if isinstance(f, frames.ForceCommand)][-1]
    status = [f for f in sent if isinstance(f, frames.Status)][-1]
    return cmd, status


@pytest.mark.parametrize("how", ["last tick", "signal", "exception"])
def test_the_node_sends_zero_force_and_safe_stop_whenever_it_ends(how: str) -> None:
    w = Wire(ticks=30 if how == "last tick" else None, idle_exit=5.0)
    if how == "exception":
        def boom(*_args: object) -> tuple[float, float, float, float]:
            raise RuntimeError("law failed")
        w.node.law.step = boom  # type: ignore[method-assign]
    feeder = threading.Thread(target=lambda: [w.probe.send(can.Message(
        arbitration_id=frames.FEEDBACK_ID,
        data=frames.encode_feedback(frames.Feedback(0.01, 0.0, k)).data,
        is_extended_id=False)) for k in range(30)], daemon=True)
    if how == "signal":
        def stop_at_10(msg: can.Message, rx_ns: int, orig=w.node.on_message) -> int:
            arrival_ns = orig(msg, rx_ns)
            if w.node.tick == 10:
                raise Stop(15)
            return arrival_ns
        w.node.on_message = stop_at_10  # type: ignore[method-assign]
    feeder.start()
    try:
        if how == "exception":
            with pytest.raises(RuntimeError, match="law failed"):
                w.node.run()
        else:
            w.node.run()
        feeder.join(5)
        cmd, status = _final(w)
        last = w.node.tick
        assert last is not None
        assert (cmd.force, cmd.tick) == (0.0, (last + 1) % 256)
        assert status.mode is frames.Mode.SAFE_STOP
    finally:
        w.close()


# ------------------------------------------------------------ receive errors

from pathlib import Path  # noqa: E402

from tests.udp_datagram import dlc10_datagram, send_datagram, udp_settings  # noqa: E402


def _feedback_msg(k: int) -> can.Message:
    frame = frames.encode_feedback(frames.Feedback(0.0, 0.0, k % 256))
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                       is_extended_id=False)


def test_a_malformed_datagram_is_counted_and_the_run_goes_on() -> None:
    """A "frame" of DLC 10 on the udp bus (python-can raises CanOperationError out of
    recv): one rejected RecvError, one log line, the run completes all its ticks."""
    settings = udp_settings()
    bus, probe = can.Bus(**settings), can.Bus(**settings)
    # the tick follows the FEEDBACK (not the wall clock): a feeder thread held off 10 ms on
    # a loaded machine latched FEEDBACK_STALE at tick 14 in CI, which is not what this is about
    node = ControllerNode(bus, NodeConfig(ControlSpec("ramp", "pid", 1000.0), ticks=20,
                                          idle_exit=30.0, wall_clock_ticks=False))

    def feed() -> None:
        for k in range(20):
            if k == 10:
                send_datagram(settings, dlc10_datagram())
            probe.send(_feedback_msg(k))
            time.sleep(0.005)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        node.run()
        feeder.join(5)
        assert node.tick == 19 and node.cycles == 20
        assert node.drive.stats.rejected == {"RecvError": 1}
        assert not node.latched and node.exit_code() == 0
    finally:
        bus.shutdown()
        probe.shutdown()


def test_a_bus_that_keeps_failing_latches_and_ends_the_node(
        caplog: pytest.LogCaptureFixture) -> None:
    """recv raising on every call (the interface gone: here python-can's virtual bus shut
    down under the node): the node latches a fault naming the receive error, ends within
    about BUS_FAIL_S and exits 1; no traceback."""
    w = Wire(idle_exit=30.0, stale_cycles=100)
    feeder = threading.Thread(target=lambda: [
        (w.probe.send(_feedback_msg(k)), time.sleep(0.002)) for k in range(10)], daemon=True)

    def closer() -> None:
        while w.node.tick is None or w.node.tick < 9:
            time.sleep(0.005)
        w.bus.shutdown()

    stopper = threading.Thread(target=closer, daemon=True)
    feeder.start()
    stopper.start()
    try:
        t0 = time.monotonic()
        w.node.run()
        assert time.monotonic() - t0 < 10
        assert w.node.latched is frames.Fault.FEEDBACK_STALE  # stale or the bus: first wins
        ended = [r.message for r in caplog.records if "the bus failed" in r.message]
        assert len(ended) == 1 and "CanOperationError: Cannot operate on a closed bus" in \
            ended[0], ended
        assert w.node.recv_errors >= 2 and w.node.exit_code() == 1
    finally:
        w.probe.shutdown()


def test_rows_are_not_retained_and_the_summary_is_streamed() -> None:
    """3000 cycles keep only the newest ROWS_KEPT rows in memory; the
    summary's counts and latency statistics cover all 3000 (streamed)."""
    from controller.node import ROWS_KEPT

    w = Wire()
    try:
        for k in range(3000):
            w.feedback(k, at=k)
            if k % 200 == 0:
                w.sent()  # drain the probe
        s = w.node.summary()
        assert len(w.node.rows) == ROWS_KEPT < 3000 and w.node.rows[-1][0] == 2999
        assert s.cycles == 3000 and s.turnaround_us is not None
        assert s.turnaround_us.n == 3000 and s.compute_us.n == 3000
    finally:
        w.close()


def test_disk_full_names_enospc_and_the_file_and_the_record_reads_back(
        tmp_path: Path) -> None:
    """ENOSPC in the record stream (before: a traceback, and the summary
    said only that the frame logger did not finish). Now the run goes on, controller.json
    names ENOSPC and the file, the record holds every complete row written before the
    disk filled, and the exit code is 1."""
    from controller.runtime.records import read_float_columns, read_json
    from tests.disk_full import fill_up

    w = Wire()
    try:
        w.node.open_record(tmp_path / "controller.csv")
        assert w.node.record is not None
        w.node.record.flush_s = 0.0  # a write at every pump: many writes, as in a long run
        fill_up(w.node.record, limit=20_000)
        for k in range(400):
            w.feedback(k, at=k)
            if k % 100 == 0:
                w.sent()
        w.node.finish(tmp_path / "controller.json")
    finally:
        w.close()
    summary = read_json(tmp_path / "controller.json")
    err = summary["record_error"]
    assert err.startswith("ENOSPC (No space left on device) writing ") and \
        str(tmp_path / "controller.csv.part") in err, err
    back = read_float_columns(tmp_path / "controller.csv")
    n = len(back["tick"])
    assert 0 < n < 400 and back["tick"] == [float(k) for k in range(n)]
    assert (tmp_path / "controller.csv").stat().st_size <= 20_000
    assert w.node.exit_code() == 1


def test_a_foreign_feedback_tick_is_a_named_fault_and_the_tick_never_jumps() -> None:
    """A second sender's FEEDBACK with tick 150 (a
    valid frame, its counter 100 ahead) one period after tick 49. Before: accepted as 100
    frames lost, the tick (and the reference) jumped to 150. Now it is further ahead than
    the kernel timestamps allow: rejected (Ahead), PEER_FAULT naming it, and the drive's
    next FEEDBACK (50) is taken as the next tick."""
    w = Wire(stale_cycles=50)

    def feedback(tick: int, stamp_tick: int) -> None:
        frame = frames.encode_feedback(frames.Feedback(0.0, 0.0, tick % 256))
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False, timestamp=1000.0 + stamp_tick * 1e-3)
        w.node.on_message(msg, w.t0 + stamp_tick * PERIOD_NS)

    try:
        for k in range(50):
            feedback(k, k)
        feedback(150, 50)  # the stranger's
        assert w.node.tick == 49
        assert w.node.latched is frames.Fault.PEER_FAULT
        assert "a FEEDBACK the drive could not have sent (FEEDBACK tick 150 is 101 ahead" \
            in w.node.fault_events[0].reason
        feedback(50, 50)
        feedback(53, 53)  # three lost: 3 periods passed, accepted
        assert w.node.tick == 53 and [r[0] for r in w.node.rows][-3:] == [49, 50, 53]
        assert w.node.rx.stats.rejected == {"Ahead": 1} and w.node.rx.stats.lost == 2
    finally:
        w.close()


def test_a_drive_that_catches_up_after_a_late_frame_is_not_a_second_sender() -> None:
    """Found by a 10-minute run at 1 kHz on a loaded machine: the drive sent tick 49
    26 periods late (its stamp at tick 75's time), then skipped to the wall clock's tick
    110. Before: "110 is 61 ahead of 49 35 periods after it", PEER_FAULT, and every
    FEEDBACK after it rejected the same way (the controller stuck, one warning a frame).
    Now the drive's clock (the least stamp - tick x period seen) bounds it: 110 at 110
    is on time, accepted with 60 lost; a stranger's 200 just after is still Ahead."""
    w = Wire(stale_cycles=100)

    def feedback(tick: int, stamp_tick: float) -> None:
        frame = frames.encode_feedback(frames.Feedback(0.0, 0.0, tick % 256))
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False, timestamp=1000.0 + stamp_tick * 1e-3)
        w.node.on_message(msg, w.t0 + round(stamp_tick * PERIOD_NS))

    try:
        for k in range(49):
            feedback(k, k + 0.2)  # 0.2 periods of latency
        feedback(49, 75.2)  # late
        feedback(110, 110.3)  # the drive on its clock again
        assert w.node.tick == 110 and not w.node.latched
        assert w.node.rx.stats.rejected == {} and w.node.rx.stats.lost == 60
        feedback(200, 111.0)  # a second sender's
        assert w.node.tick == 110 and w.node.latched is frames.Fault.PEER_FAULT
        assert "(FEEDBACK tick 200 is 90 ahead of 110" in w.node.fault_events[0].reason
    finally:
        w.close()


def test_a_third_partys_feedback_on_a_real_bus_is_rejected_by_name() -> None:
    """On the own-frames profile, as the CiA 402 tests do it: the node runs on
    python-can's virtual bus against a drive thread sending FEEDBACK a period apart, and
    a raw client on the same bus sends one valid FEEDBACK (codec, CRC and counter right)
    with tick 150 while the drive is near tick 40. The node latches PEER_FAULT naming the
    second sender, its tick never reaches 150 (every row's tick is one the drive sent),
    and it commands zero force from then on; exit code 1."""
    from controller.node import RESYNC_PERIODS

    channel = f"node-test-{next(_CHANNELS)}"
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    stranger = can.Bus(interface="virtual", channel=channel)
    n = 80
    node = ControllerNode(bus, NodeConfig(ControlSpec("ramp", "pid", 1000.0), ticks=n,
                                          stale_cycles=RESYNC_PERIODS - 1, idle_exit=5.0))
    forces: list[tuple[int, float]] = []

    def drive() -> None:
        t0 = time.monotonic() + 0.05
        for k in range(n):
            time.sleep(max(0.0, t0 + k * 1e-3 - time.monotonic()))
            drive_bus.send(_feedback_msg(k))
            if k == 40:
                stranger.send(_feedback_msg(150))
            msg = drive_bus.recv(0.0)
            while msg is not None:
                frame = frames.decode_can(msg)
                if isinstance(frame, frames.ForceCommand):
                    forces.append((frame.tick, frame.force))
                msg = drive_bus.recv(0.0)

    feeder = threading.Thread(target=drive, daemon=True)
    feeder.start()
    try:
        node.run()
        feeder.join(10)
        ev = node.fault_events
        assert ev and ev[0].fault == "PEER_FAULT" and ev[0].reason.startswith(
            "a FEEDBACK the drive could not have sent (FEEDBACK tick 150 is "), ev
        assert "a second sender on the bus" in ev[0].reason
        assert node.rx.stats.rejected.get("Ahead") == 1
        ticks = [r[0] for r in node.rows]
        assert max(ticks) == n - 1 and ticks == sorted(ticks) and 150 not in ticks
        assert all(u == 0.0 for k, u in forces if k > ev[0].tick)
        assert node.exit_code() == 1
    finally:
        for b in (bus, drive_bus, stranger):
            b.shutdown()


def test_the_task_starts_where_the_axis_stands() -> None:
    """A real axis stands wherever it stands: the reference is relative to the position
    read at tick 0, and the trace's desired positions are absolute."""
    w = Wire(relative_start=True, extent=(0.0, 0.06))
    try:
        for k in range(5):
            w.feedback(k, at=k, x=0.05)
        origin = w.node.origin
        assert origin is not None and abs(origin - 0.05) < 1e-6 and not w.node.latched
        ramp = w.node.law.reference  # xd(t) = 0.02 t from the start
        i = w.node.columns.index("xd")
        xd = [row[i] for row in w.node.rows]
        assert xd == [origin + ramp.sample(k * 1e-3).xd for k in range(5)]
        # standing at the reference, the PID asks for its feed-forward only: no step to 0
        forces = [f.force for f in w.sent() if isinstance(f, frames.ForceCommand)]
        assert max(abs(u) for u in forces) < 0.2, forces
    finally:
        w.close()


def test_a_task_that_would_leave_the_window_from_the_start_latches_before_it_moves() -> None:
    from controller.node import Limits

    w = Wire(relative_start=True, extent=(-0.01, 0.11),
             limits=Limits(x_min=-0.1, x_max=0.1))
    try:
        w.feedback(0, at=0, x=0.05)
        assert w.node.latched is frames.Fault.LIMIT_POSITION
        reason = w.node.fault_events[0].reason
        assert "from x = 50.0 mm needs [40.0, 160.0] mm" in reason, reason
        assert "outside the window [-100, 100] mm: nothing was moved" in reason
        forces = [f.force for f in w.sent() if isinstance(f, frames.ForceCommand)]
        assert forces and all(u == 0.0 for u in forces)
    finally:
        w.close()
