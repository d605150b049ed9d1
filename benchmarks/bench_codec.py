"""Frame codecs of the cyclic path, per frame, against their baselines in the same run.

    python benchmarks/bench_codec.py [--frames 20000]

This project's DBC frames: the precompiled layouts (`controller.bus.own.frames`) against
cantools' generic encode / decode of the same messages with the same checks (what the
nodes used before).
CiA 402 PDOs: the precompiled struct codecs (`controller.bus.canopen.pdo`) against the canopen
library's PdoMap path (set each mapped variable, read each back from a received frame),
on the CST mapping of the project's EDS. Best of three runs, microseconds per frame.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import can
import canopen

from controller.bus.canopen import eds
from controller.bus.own import frames
from controller.bus.own.crc import frame_crc
from controller.bus.own.dbc import DB


def _us(fn: Callable[[], object], n: int) -> float:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def _cantools_encode_feedback(fb: frames.Feedback) -> bytes:
    fmt = frames.SIGNAL_FORMATS
    msg = DB.get_message_by_name("FEEDBACK")
    raw = {"Position": frames.to_raw(fmt[("FEEDBACK", "Position")], fb.position),
           "Velocity": frames.to_raw(fmt[("FEEDBACK", "Velocity")], fb.velocity),
           "Tick": fb.tick % 256, "Crc": 0}
    data = bytearray(msg.encode(raw, scaling=False, strict=True))
    data[7] = frame_crc(msg.frame_id, data)
    return bytes(data)


def _cantools_decode_feedback(arbitration_id: int, data: bytes) -> frames.Feedback:
    """The nodes' decode of a FEEDBACK frame before the layouts were compiled: the same
    checks (DLC, CRC, reserved bits, ranges), the values read by cantools."""
    msg = DB.get_message_by_frame_id(arbitration_id)
    if len(data) != msg.length or data[7] != frame_crc(arbitration_id, data):
        raise frames.FrameError(arbitration_id, "bad frame")
    used = 0
    for sig in msg.signals:
        used |= frames.SIGNAL_FORMATS[(msg.name, sig.name)].mask
    if int.from_bytes(data, "little") & ~used:
        raise frames.FrameError(arbitration_id, "reserved bits")
    raw = msg.decode(data, decode_choices=False, scaling=False)
    v = {k: frames.from_raw(frames.SIGNAL_FORMATS[(msg.name, k)], int(r))
         for k, r in raw.items()}
    return frames.Feedback(v["Position"], v["Velocity"], int(v["Tick"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000, help="frames per timing")
    n = ap.parse_args().frames

    fb = frames.Feedback(0.0123, -0.004, 17)
    frame = frames.encode_feedback(fb)
    msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                      is_extended_id=False)
    assert _cantools_encode_feedback(fb) == frame.data
    assert _cantools_decode_feedback(frame.arbitration_id, frame.data) == frames.decode_can(msg)
    rows = [("FEEDBACK encode", _us(lambda: frames.encode_feedback(fb), n),
             _us(lambda: _cantools_encode_feedback(fb), n)),
            ("FEEDBACK check+decode", _us(lambda: frames.decode_can(msg), n),
             _us(lambda: _cantools_decode_feedback(frame.arbitration_id, frame.data), n))]

    od = eds.load_od(node_id=5)
    rpdo, tpdo1, _ = (eds.codec(od, layout) for layout in eds.CST_PDOS)
    network = canopen.Network()  # not connected: only the PDO maps are used
    node = network.add_node(5, od)
    node.pdo.read(from_od=True)
    rmap, tmap = node.rpdo[1], node.tpdo[1]
    data = tpdo1.encode(0x1237, 123456)

    def canopen_encode() -> bytes:
        rmap["Controlword"].raw = 0x0F
        rmap["Target torque"].raw = 123
        return bytes(rmap.data)

    def canopen_decode() -> tuple[int, int]:
        tmap.data = bytearray(data)
        return tmap["Statusword"].raw, tmap["Position actual value"].raw

    assert canopen_encode() == rpdo.encode(0x0F, 123)
    assert canopen_decode() == tpdo1.decode(data)
    rows += [("RPDO1 encode", _us(lambda: rpdo.encode(0x0F, 123), n), _us(canopen_encode, n)),
             ("TPDO1 decode", _us(lambda: tpdo1.decode(data), n), _us(canopen_decode, n))]

    print(f"codecs, us per frame (best of 3 x {n}); baseline: cantools / canopen")
    print(f"  {'frame':<24}{'ours':>8}{'baseline':>10}{'speed-up':>10}")
    for name, ours, base in rows:
        print(f"  {name:<24}{ours:8.2f}{base:10.2f}{base / ours:9.1f}x")


if __name__ == "__main__":
    main()
