"""Record golden frame vectors of the cyclic entry (fc_cycle.c) from the Python node.

    python firmware_ref/gen_frame_vectors.py [--out firmware_ref/frame_vectors]

The Python controller node (`controller.node.ControllerNode` with the friction-hil
profile, `--arith fixed` adaptive compensator) is fed in lockstep, in this process: each
period the plant (`plant_emulator.plant.stepper.Plant`) is sampled into FEEDBACK(k), the
drive's DRIVE_STATUS goes out on its phase, invalid frames are injected on a fixed plan
(bad CRC, wrong DLC, out of range, reserved bits, unknown and extended IDs, an own ID, a
duplicate, an older tick, a lost FEEDBACK), each frame is handed to
`ControllerNode.on_message`, and what the node sends on its (python-can virtual) bus is
recorded; the plant then applies the FORCE_CMD answering k. Each case ends in a latched
fault (the drive's FAULT, the force, velocity or position limit), so the zero-force path
is in the vectors.

File format (firmware_ref/cycle_io.c reads it; '#' lines are comments):
    params,<44 words of fc_params_t>
    limits,x_min,x_max,v_max,u_max,stale_cycles      (wire words, inclusive)
    period,<k>                                        one per fc_cycle call, then:
    ref,<tick>,xd,vd,ad                               nominal reference words of a tick
    timing,<flags>                                    DEADLINE_MISS / CMD_STALE the node
                                                      measured in the period (if any)
    rx,<id>,<dlc>,<len>,<flags>,<16 hex digits>       frames received, in order
    tx,<id>,<dlc>,<len>,<flags>,<16 hex digits>       frames the node sent
A C replay prints the file without comments when fc_cycle sends what the node sent.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import can

from controller.bus.own import crc, frames
from controller.fixed.c_cycle import limit_words as c_limit_words
from controller.fixed.qformat import FX
from controller.fixed.registry import ControlSpec
from controller.fixed.step import flatten
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.node import ControllerNode, Limits, NodeConfig
from controller.runtime.timing import gc_paused, now_ns
from plant_emulator.plant.stepper import Plant, PlantState

OUT = Path(__file__).resolve().parent / "frame_vectors"
FLAG_EXT, FLAG_RTR, FLAG_ERR, FLAG_FD = 1, 2, 4, 8
TIMING = frames.Fault.DEADLINE_MISS | frames.Fault.CMD_STALE


@dataclass(frozen=True)
class FrameCase:
    name: str
    task: str
    pe: tuple[Tone, ...]
    periods: int
    limits: Limits
    peer_fault_at: int | None = None  # DRIVE_STATUS FAULT sent in this period
    overrides: dict[str, object] = field(default_factory=dict)


CASES = (
    FrameCase("sine_injected_peer_fault", "sine", (Tone(0.01, 2.0),), 1500,
              Limits(force=1e3, x_min=-3.9, x_max=3.9, v_max=3.9), peer_fault_at=1400),
    # the force limit trips at tick 135 (the step's transient with +50 % estimates)
    FrameCase("step_force_limit", "step", (Tone(0.02, 5.0),), 600,
              Limits(force=20.0, x_min=-3.9, x_max=3.9, v_max=3.9),
              overrides={"theta0_scale": 1.5}),
    # the velocity limit trips at tick 178, the position limit (x_min) at tick 323
    FrameCase("sine_velocity_limit", "sine", (Tone(0.01, 2.0),), 400,
              Limits(force=1e3, x_min=-3.9, x_max=3.9, v_max=0.1)),
    FrameCase("sine_position_limit", "sine", (Tone(0.01, 2.0),), 500,
              Limits(force=1e3, x_min=-0.02, x_max=3.9, v_max=3.9)),
)

#: period -> what is injected (before the period's FEEDBACK unless it says after)
INJECT = {100: "bad_crc", 150: "short", 200: "out_of_range", 250: "reserved", 300: "unknown",
          330: "extended", 340: "remote", 345: "error_frame", 350: "duplicate",
          400: "older", 450: "lost", 500: "own_id", 600: "fd"}


def _msg(fid: int, data: bytes, dlc: int | None = None, **kw: bool) -> can.Message:
    kw.setdefault("is_extended_id", False)
    return can.Message(arbitration_id=fid, data=data, dlc=len(data) if dlc is None else dlc,
                       check=False, timestamp=0.0, **kw)


def _with_crc(fid: int, data: bytearray) -> bytes:
    data[7] = crc.frame_crc(fid, data)
    return bytes(data)


def _line(tag: str, m: can.Message) -> str:
    flags = ((FLAG_EXT if m.is_extended_id else 0) | (FLAG_RTR if m.is_remote_frame else 0)
             | (FLAG_ERR if m.is_error_frame else 0) | (FLAG_FD if m.is_fd else 0))
    data = bytes(m.data or b"")[:8]
    padded = data.ljust(8, bytes(1)).hex()
    return f"{tag},{m.arbitration_id},{m.dlc},{len(data)},{flags},{padded}"


def _injected(kind: str, fb: can.Message, prev: can.Message | None, k: int
              ) -> tuple[list[can.Message], list[can.Message], bool]:
    """(frames before, frames after the period's FEEDBACK, send the FEEDBACK?)"""
    fid = frames.FEEDBACK_ID
    good = bytearray(fb.data)
    if kind == "bad_crc":
        bad = bytearray(good)
        bad[0] ^= 0x40
        return [_msg(fid, bytes(bad))], [], True
    if kind == "short":
        return [_msg(fid, bytes(good[:7]))], [], True
    if kind == "out_of_range":
        oor = bytearray(good)
        oor[0:3] = (1 << 23).to_bytes(3, "little")  # raw -2^23: the pattern never sent
        return [_msg(fid, _with_crc(fid, oor))], [], True
    if kind == "reserved":
        st = frames.encode_status(frames.Status("DRIVE", frames.Mode.RUN, frames.Fault(0),
                                                k, 0))
        data = bytearray(st.data)
        data[2] |= 0x10  # bit 20: reserved
        return [_msg(st.arbitration_id, _with_crc(st.arbitration_id, data))], [], True
    if kind == "unknown":
        return [_msg(0x123, _with_crc(0x123, bytearray(8)))], [], True
    if kind == "extended":
        return [_msg(fid, bytes(good), is_extended_id=True)], [], True
    if kind == "remote":
        return [_msg(fid, b"", dlc=8, is_remote_frame=True)], [], True
    if kind == "error_frame":
        return [_msg(0, b"", is_error_frame=True)], [], True
    if kind == "fd":
        return [_msg(fid, bytes(good), is_fd=True)], [], True
    if kind == "duplicate":
        return [], [_msg(fid, bytes(good))], True
    if kind == "older" and prev is not None:
        return [], [_msg(fid, bytes(prev.data))], True
    if kind == "lost":
        return [], [], False
    if kind == "own_id":
        cmd = frames.encode_force_command(frames.ForceCommand(77.0, k, 3))
        return [_msg(cmd.arbitration_id, cmd.data)], [], True
    return [], [], True


def record(case: FrameCase) -> list[str]:
    params = dataclasses.replace(ControllerParams(), **case.overrides)
    spec = ControlSpec(case.task, "adaptive", 1000.0, case.pe, params, "fixed")
    cfg = NodeConfig(spec, limits=case.limits, wall_clock_ticks=False)
    channel = f"fc_frame_vectors_{uuid.uuid4().hex}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    tap = can.Bus(interface="virtual", channel=channel)
    try:
        node = ControllerNode(node_bus, cfg)
        node.warm_up()
        with gc_paused():
            return _run(case, node, tap)
    finally:
        node_bus.shutdown()
        tap.shutdown()


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


def _run(case: FrameCase, node: ControllerNode, tap: can.BusABC) -> list[str]:
    ctrl = node.law.controller
    fixed = ctrl.fixed  # type: ignore[attr-defined]
    reference = node.law.reference
    lim = case.limits
    lines = [f"# friction-hil fc_cycle golden frame vectors: {case.name}",
             f"# task {case.task}, p.e. {case.pe}, limits {lim}, overrides {case.overrides}",
             "# generated by firmware_ref/gen_frame_vectors.py from controller.node "
             "(lockstep, in-process)",
             "params," + ",".join(str(w) for w in _words(fixed)),
             "limits," + ",".join(str(w) for w in limit_words(lim, node.cfg.stale_cycles))]
    plant, s = Plant(), PlantState()
    prev_fb: can.Message | None = None
    force = 0.0
    status_alive = 0
    for k in range(case.periods):
        t = k * ctrl.dt
        s = PlantState(s.x, s.v, s.z, s.ua, t, s.h)
        fb = frames.encode_feedback(frames.Feedback(s.x, s.v, k), saturate=True)
        fb_msg = _msg(fb.arbitration_id, fb.data)
        before, after, send_fb = _injected(INJECT.get(k, ""), fb_msg, prev_fb, k)
        rx = list(before) + ([fb_msg] if send_fb else []) + list(after)
        if k % 10 == 0 or k == case.peer_fault_at:
            mode = frames.Mode.FAULT if k == case.peer_fault_at else frames.Mode.RUN
            st = frames.encode_status(frames.Status("DRIVE", mode, frames.Fault(0), k,
                                                    status_alive))
            status_alive += 1
            rx.append(_msg(st.arbitration_id, st.data))
        nom = reference.nominal(t)
        lines.append(f"period,{k}")
        lines.append(f"ref,{k},{FX.to_raw(nom.xd)},{FX.to_raw(nom.vd)},{FX.to_raw(nom.ad)}")
        sent: list[can.Message] = []
        timing = frames.Fault(0)
        for m in rx:
            pending = node.flags & TIMING
            node.on_message(m, now_ns())
            now_sent = _drain(tap)
            seen = node.flags & TIMING
            for out in now_sent:
                if out.arbitration_id == frames.CTRL_STATUS_ID:
                    seen |= frames.decode_can(out).faults & TIMING  # type: ignore[union-attr]
            timing |= seen & ~pending
            sent += now_sent
        if timing:  # what the platform measured (a cycle past its 1 ms): an input of C
            lines.append(f"timing,{timing.value}")
        lines += [_line("rx", m) for m in rx]
        lines += [_line("tx", m) for m in sent]
        for m in sent:
            if m.arbitration_id == frames.FORCE_CMD_ID:
                force = frames.decode_can(m).force  # type: ignore[union-attr]
        if send_fb:
            prev_fb = fb_msg
        s = plant.advance(s, force, ctrl.dt)
    if not node.latched:
        raise RuntimeError(f"{case.name}: no fault latched; the case should end in one "
                           f"({node.rx.stats}, {node.drive.peer_fault})")
    return lines


def _words(fixed: object) -> list[int]:
    return list(flatten(fixed))  # type: ignore[arg-type]


def limit_words(lim: Limits, stale_cycles: int) -> list[int]:
    """controller.node.Limits as fc_limits_t words (`controller.fixed.c_cycle.limit_words`,
    the conversion the node's --c-cycle uses)."""
    w = c_limit_words(lim.x_min, lim.x_max, lim.v_max, lim.force, stale_cycles)
    return [w.x_min, w.x_max, w.v_max, w.u_max, w.stale_cycles]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for case in CASES:
        path = args.out / f"{case.name}.csv"
        lines = record(case)
        path.write_text("\n".join(lines) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
