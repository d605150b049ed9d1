"""Lockstep HIL with the firmware's frame layer in C (``--c-cycle``): the controller node
hands every received frame to fc_cycle (firmware_ref/fc_cycle.c in libfc.so) and sends
exactly the frames it returns. The run equals the run of the Python node (``--arith
fixed``) bit for bit: the merged trace and each node's record in every column but the
wall-clock ones, and every frame on the bus (the frame log), the controller's in order,
invalid frames injected from a third process into both runs. Native only: the C cycle is
not about the bus (the vcan0 guest runs the Python node's lockstep test)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hil_helpers import REPORT, bitwise_equal, differing_columns, read_log, scenario

from controller.bench.fault_injector import LIVE_FAULTS, read_sent
from controller.bench.hil import run_hil
from controller.bench.profiles import HilConfig
from controller.bus.own import frames
from controller.fixed.c_step import build
from controller.node import Limits

WIDE = Limits(force=1e3, x_min=-3.9, x_max=3.9, v_max=3.9)  # equality, not supervision
CONTROLLER_IDS = {frames.FORCE_CMD_ID, frames.CTRL_STATUS_ID, frames.TELEMETRY_ID}
COUNT = 5  # injections per class of invalid frames


@pytest.fixture(scope="module")
def runs(hil_env, tmp_path_factory) -> dict:
    build()  # the node's make finds libfc.so up to date (firmware_ref/build)
    s = scenario("--task", "step", "--controller", "adaptive", "--arith", "fixed",
                 "--duration", "1.0", "--rate", "1000", "--pe", "0.02@5", "--set",
                 "controller.theta0_scale=1.5")
    out = {}
    for name, c_cycle, inject in (("python", False, ()), ("c", True, ()),
                                  ("c_injected", True, LIVE_FAULTS)):
        d = tmp_path_factory.mktemp(f"c_cycle_{name}")
        t0 = time.monotonic()
        res = run_hil(HilConfig(s, "lockstep", hil_env.transport, limits=WIDE, plot=False,
                                inject=inject, inject_count=COUNT,
                                c_cycle=c_cycle), d)
        out[name] = {"res": res, "out": d, "wall": time.monotonic() - t0}
    out["scenario"] = s
    return out


def _frames(out, ids: set[int] | None) -> list[tuple[int, bytes]]:
    """Frames of the log (not the injected ones), of `ids` (None: all), in the order
    logged (the interleaving of two senders is the wall clock's; one sender's is not)."""
    sent = out / "injected.csv"
    injected = {(m.arbitration_id, bytes(m.data)) for m in read_sent(sent)} \
        if sent.exists() else set()
    return [(m.arbitration_id, bytes(m.data)) for m in read_log(out / "frames.blf")
            if (m.arbitration_id, bytes(m.data)) not in injected
            and (ids is None or m.arbitration_id in ids)]


def _record_differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict:
    bad = {}
    for name in sorted(set(a) | set(b)):
        if name.endswith("_ns"):  # wall-clock instants and durations
            continue
        if name not in a or name not in b or not bitwise_equal(a[name], b[name]):
            bad[name] = "differs" if name in a and name in b else "missing"
    return bad


def test_c_cycle_run_equals_the_python_node_bit_for_bit(runs) -> None:
    py, c, s = runs["python"]["res"], runs["c"]["res"], runs["scenario"]
    assert py.summary.n_steps == c.summary.n_steps == s.n_steps
    assert py.summary.faults.controller == c.summary.faults.controller == []
    assert set(c.trace.names) == set(py.trace.names)
    assert differing_columns(c.trace, py.trace) == {}
    assert _record_differences(c.controller, py.controller) == {}
    assert _record_differences(c.drive, py.drive) == {}
    want = _frames(runs["python"]["out"], CONTROLLER_IDS)
    got = _frames(runs["c"]["out"], CONTROLLER_IDS)
    assert len(want) >= s.n_steps + s.n_steps // 10  # FORCE_CMD each tick, status, pages
    assert got == want
    drive_ids = {frames.FEEDBACK_ID, frames.DRIVE_STATUS_ID}  # each sender in its order
    assert _frames(runs["c"]["out"], drive_ids) == _frames(runs["python"]["out"], drive_ids)
    assert len(_frames(runs["c"]["out"], None)) == len(want) + len(
        _frames(runs["python"]["out"], drive_ids))  # nothing else on the bus
    assert c.summary.frames.controller == py.summary.frames.controller
    assert c.summary.frames.controller_tx == py.summary.frames.controller_tx
    REPORT.append(f"lockstep --c-cycle: {s.n_steps} ticks, {len(got)} controller frames "
                  f"bit-exact with the Python node (wall {runs['c']['wall']:.1f} s, Python "
                  f"node {runs['python']['wall']:.1f} s)")


#: what invalid frames raise in the next CTRL_STATUS: which status carries them depends
#: on when the injector's frames arrive (wall clock), in the C as in the Python node
RX_FLAGS = (frames.Fault.CRC_ERROR | frames.Fault.DLC_ERROR | frames.Fault.RANGE_ERROR
            | frames.Fault.COUNTER_ERROR)


def _status_without_rx_flags(fr: tuple[int, bytes]) -> object:
    fid, data = fr
    if fid != frames.CTRL_STATUS_ID:
        return fr
    st = frames.decode(fid, data)
    return (st.mode, st.faults & ~RX_FLAGS, st.tick, st.alive)  # type: ignore[union-attr]


def test_c_cycle_rejects_injected_frames_and_they_change_nothing(runs) -> None:
    """The C receiver on a live bus with invalid frames from a third process: each class
    rejected and counted as the Python receiver does (tests/hil/test_hil_lockstep.py),
    and the run is the clean run's, trace and frames (CTRL_STATUS but its receive-error
    flags)."""
    inj, py, out = runs["c_injected"]["res"], runs["python"]["res"], runs["c_injected"]["out"]
    ctrl = inj.summary.frames.controller
    assert ctrl is not None
    foreign = COUNT + 8 * COUNT  # "unknown" + "flood"
    assert ctrl.rejected == {"BadCrc": COUNT, "WrongDlc": COUNT, "OutOfRange": COUNT,
                             "UnknownId": foreign}
    assert ctrl.lost == 0
    assert differing_columns(inj.trace, py.trace) == {}
    got = [_status_without_rx_flags(f) for f in _frames(out, CONTROLLER_IDS)]
    want = [_status_without_rx_flags(f) for f in _frames(runs["python"]["out"],
                                                          CONTROLLER_IDS)]
    assert got == want
    log = (out / "controller.log").read_text()
    assert "fc_cycle rejected frame 0x010 (DLC 8) [BadCrc]" in log
