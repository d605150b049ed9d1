"""The node on the C frame layer (controller/drives/own_c.py, ``--c-cycle``) against the
Python node, in this process on a python-can virtual bus: the received frames of the
golden frame vectors (firmware_ref/frame_vectors: invalid frames of every class, a lost
FEEDBACK, each case ending in a latched fault) go to both nodes frame by frame; they send
the same bytes, record the same rows (all but the wall-clock columns) and latch the same
faults at the same ticks with the same counts. (The HIL over a bus: tests/hil.)"""

from __future__ import annotations

import dataclasses
import math
import runpy
import struct
import uuid
from collections import deque
from pathlib import Path

import can
import pytest

from controller.bus.own import crc, frames
from controller.drives.own_c import CCycleDrive, CCycleLaw, CycleMismatch
from controller.fixed.c_cycle import CCycleLib
from controller.fixed.c_step import FIRMWARE_DIR, CStep, build
from controller.fixed.registry import ControlSpec
from controller.law.params import ControllerParams
from controller.node import ControllerNode, NodeConfig
from controller.runtime.timing import now_ns

GEN = runpy.run_path(str(FIRMWARE_DIR / "gen_frame_vectors.py"))
CASES = {c.name: c for c in GEN["CASES"]}
WALL_CLOCK = {"rx_ns", "kernel_rx_ns", "tx_ns", "turnaround_ns", "compute_ns"}


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> CCycleLib:
    out = build(tmp_path_factory.mktemp("own_c"), targets=("so",))
    return CCycleLib(CStep(out / "libfc.so"))


def received(path: Path) -> list[can.Message]:
    """The rx lines of a frame-vector file as python-can messages, in order."""
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("rx,"):
            fid, dlc, n, flags, hexdata = line.split(",")[1:]
            f = int(flags)
            out.append(can.Message(arbitration_id=int(fid), dlc=int(dlc),
                                   data=bytes.fromhex(hexdata)[: int(n)],
                                   is_extended_id=bool(f & 1), is_remote_frame=bool(f & 2),
                                   is_error_frame=bool(f & 4), is_fd=bool(f & 8),
                                   check=False))
    return out


def shifted(msgs: list[can.Message], metres: float) -> list[can.Message]:
    """Every valid FEEDBACK moved by `metres` (position word + offset, CRC again)."""
    out = []
    for m in msgs:
        try:
            ok = isinstance(frames.decode_can(m), frames.Feedback)
        except frames.FrameError:
            ok = False
        if ok:
            data = bytearray(m.data)
            raw = int.from_bytes(data[0:3], "little", signed=True) + round(metres * 2**21)
            data[0:3] = raw.to_bytes(3, "little", signed=True)
            data[7] = crc.frame_crc(m.arbitration_id, data)
            m = can.Message(arbitration_id=m.arbitration_id, data=bytes(data),
                            is_extended_id=False)
        out.append(m)
    return out


def run_node(case: object, msgs: list[can.Message], lib: CCycleLib | None,
             relative_start: bool = False) -> dict:
    """One node (C frame layer if `lib`) fed `msgs`, then left as `run` leaves it."""
    params = dataclasses.replace(ControllerParams(), **case.overrides)  # type: ignore[attr-defined]
    spec = ControlSpec(case.task, "adaptive", 1000.0, case.pe, params, "fixed")  # type: ignore[attr-defined]
    cfg = NodeConfig(spec, limits=case.limits, wall_clock_ticks=False,  # type: ignore[attr-defined]
                     relative_start=relative_start)
    channel = f"own_c_{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as bus, \
            can.Bus(interface="virtual", channel=channel) as tap:
        drive = law = None
        if lib is not None:
            drive = CCycleDrive(bus, spec, round(1e9 * cfg.dt), cfg.limits, relative_start,
                                None, lib)
            law = CCycleLaw(spec, drive)
        node = ControllerNode(bus, cfg, drive, law)
        node.rows = deque()  # all of them
        node.warm_up()
        for m in msgs:
            node.on_message(m, now_ns())
        node.mode = frames.Mode.SAFE_STOP  # as ControllerNode.run leaves
        node.drive.close(node)
        sent = []
        while (m := tap.recv(0.0)) is not None:
            sent.append((m.arbitration_id, bytes(m.data)))
    keep = [i for i, name in enumerate(node.columns) if name not in WALL_CLOCK]
    rows = [tuple(struct.pack("<d", float(r[i])) for i in keep) for r in node.rows]
    s = node.summary()
    return {"sent": sent, "rows": rows, "columns": [node.columns[i] for i in keep],
            "faults": [(e.tick, e.fault) for e in s.fault_events], "rx": s.rx, "tx": s.tx,
            "mode": s.final_mode, "exit": node.exit_code(), "cycles": node.cycles}


def first_difference(a: dict, b: dict) -> str:
    for key in ("sent", "rows"):
        for i, (x, y) in enumerate(zip(a[key], b[key], strict=False)):
            if x != y:
                return f"{key}[{i}]: {x} != {y}"
    return ""


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_node_equals_the_python_node(lib: CCycleLib, name: str) -> None:
    msgs = received(FIRMWARE_DIR / "frame_vectors" / f"{name}.csv")
    py, c = run_node(CASES[name], msgs, None), run_node(CASES[name], msgs, lib)
    assert c["columns"] == py["columns"]
    assert len(c["sent"]) == len(py["sent"]) and len(c["rows"]) == len(py["rows"])
    assert c == py, first_difference(c, py)
    assert py["faults"] and py["exit"] == 1 and py["rx"].rejected  # a fault, rejections


def test_c_node_starts_the_task_where_the_axis_stands(lib: CCycleLib) -> None:
    """Relative start (the run's default): the axis 0.25 m off zero; fc_step sees the
    origin folded into the reference words, the Python step subtracts it from x: the same
    bits (x and the origin are wire words)."""
    case = CASES["sine_injected_peer_fault"]
    msgs = shifted(received(FIRMWARE_DIR / "frame_vectors" / f"{case.name}.csv"), 0.25)
    py = run_node(case, msgs, None, relative_start=True)
    c = run_node(case, msgs, lib, relative_start=True)
    assert c == py, first_difference(c, py)
    x = py["columns"].index("x_meas")
    assert math.isclose(struct.unpack("<d", py["rows"][0][x])[0], 0.25, abs_tol=1e-3)


def test_a_disagreement_ends_the_cycle(lib: CCycleLib) -> None:
    """The node's cross-check is real: a node whose limit differs from the one C was
    given (force limit 20 N in C, 1 kN in the node) stops at the tick they part."""
    case = CASES["step_force_limit"]
    msgs = received(FIRMWARE_DIR / "frame_vectors" / f"{case.name}.csv")
    params = dataclasses.replace(ControllerParams(), **case.overrides)
    spec = ControlSpec(case.task, "adaptive", 1000.0, case.pe, params, "fixed")
    cfg = NodeConfig(spec, limits=dataclasses.replace(case.limits, force=1e3),
                     wall_clock_ticks=False)
    with can.Bus(interface="virtual", channel=f"own_c_{uuid.uuid4().hex}") as bus:
        drive = CCycleDrive(bus, spec, 1_000_000, case.limits, False, None, lib)
        node = ControllerNode(bus, cfg, drive, CCycleLaw(spec, drive))
        with pytest.raises(CycleMismatch, match="tick 135"):
            for m in msgs:
                node.on_message(m, now_ns())


def _feedback(k: int) -> can.Message:
    fb = frames.encode_feedback(frames.Feedback(0.001 * k, 0.01 * (k % 7), k))
    return can.Message(arbitration_id=fb.arbitration_id, data=fb.data, is_extended_id=False)


def stale_rearm_run(lib: CCycleLib | None) -> dict:
    """Twenty FEEDBACKs, the node's window of silence passes (stale), a re-arm, twenty
    more; frames, rows, fault events. (C: then its heartbeat while latched and silent.)"""
    case = CASES["sine_velocity_limit"]
    spec = ControlSpec(case.task, "adaptive", 1000.0, case.pe, ControllerParams(), "fixed")
    cfg = NodeConfig(spec, limits=CASES["sine_injected_peer_fault"].limits,
                     wall_clock_ticks=False, lockstep_timeout=0.5)
    channel = f"own_c_{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as bus, \
            can.Bus(interface="virtual", channel=channel) as tap:
        drive = law = None
        if lib is not None:
            drive = CCycleDrive(bus, spec, 1_000_000, cfg.limits, False, None, lib)
            law = CCycleLaw(spec, drive)
        node = ControllerNode(bus, cfg, drive, law)
        for k in range(20):
            node.on_message(_feedback(k), now_ns())
        node._check_stale(node.last_valid_ns + 600_000_000)  # 0.6 s silent > 0.5 s
        latched = node.latched
        node.rearm()
        for k in range(20, 40):
            node.on_message(_feedback(k), now_ns())
        sent = []
        while (m := tap.recv(0.0)) is not None:
            sent.append((m.arbitration_id, bytes(m.data)))
        faults = [(e.tick, e.fault) for e in node.fault_events]
        beats = []
        if lib is not None:  # latched again, then silent: C's CTRL_STATUS heartbeat
            t = node.last_valid_ns + 600_000_000
            node._on_timer(t)
            for i in range(1, 45):
                node._on_timer(t + i * 1_000_000)
            while (m := tap.recv(0.0)) is not None:
                beats.append(frames.decode(m.arbitration_id, bytes(m.data)))
    rows = [tuple(struct.pack("<d", float(x)) for i, x in enumerate(r)
                  if node.columns[i] not in WALL_CLOCK) for r in node.rows]
    return {"sent": sent, "rows": rows[:40], "latched": latched, "beats": beats,
            "faults": faults}


def test_c_node_latches_on_the_nodes_window_and_rearms_as_python(lib: CCycleLib) -> None:
    """Lockstep silence is the node's to measure: its stale latch latches C
    (fc_cycle_latch: CTRL_STATUS FAULT at once), a re-arm (SIGUSR1) starts the C step
    afresh; the frames and rows are the Python node's. Latched and silent, C's heartbeat
    sends CTRL_STATUS every 10 periods of the node's timer."""
    py, c = stale_rearm_run(None), stale_rearm_run(lib)
    assert py["latched"] == c["latched"] == frames.Fault.FEEDBACK_STALE
    assert c["faults"] == py["faults"] == [(19, "FEEDBACK_STALE")]
    assert c["rows"] == py["rows"] and len(c["rows"]) == 40
    assert c["sent"] == py["sent"], first_difference(c, py)
    status = [frames.decode(i, d) for i, d in py["sent"] if i == frames.CTRL_STATUS_ID]
    assert any(s.mode is frames.Mode.FAULT for s in status)  # type: ignore[union-attr]
    beats = c["beats"]
    assert beats[0].mode is frames.Mode.FAULT and beats[0].faults & frames.Fault.FEEDBACK_STALE
    assert 3 <= len(beats) <= 5 and all(isinstance(b, frames.Status) for b in beats), beats
