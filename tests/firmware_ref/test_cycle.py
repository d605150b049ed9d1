"""The frame layer in C (firmware_ref/fc_cycle.c): CRC-8, and the receive validation
against the Python receiver (controller/bus/own/receiver.py) over randomized frames: the
same accept / reject decision, reason, counts and fault flags, frame by frame."""

from __future__ import annotations

import ctypes
import logging
import random
import shutil
import subprocess
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.bus.own import crc, frames
from controller.bus.own.receiver import Receiver
from controller.drives.own_c import to_c
from controller.fixed.c_cycle import REF_FN, VERDICTS, CCycleLib, CFrame, CRx, CRxInfo, limit_words
from controller.fixed.c_step import FIRMWARE_DIR, CStep, build
from controller.fixed.vectors import parse_vectors
from controller.node import Limits

OWN = {frames.FORCE_CMD_ID, frames.CTRL_STATUS_ID, frames.TELEMETRY_ID}
IDS = [frames.FEEDBACK_ID, frames.DRIVE_STATUS_ID, *sorted(OWN)]
SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
QUIET = logging.getLogger("test_cycle.receiver")
QUIET.setLevel(logging.CRITICAL)


@pytest.fixture(scope="module")
def cyc(tmp_path_factory: pytest.TempPathFactory) -> CCycleLib:
    out = build(tmp_path_factory.mktemp("fc_cycle"), targets=("so",))
    return CCycleLib(CStep(out / "libfc.so"))


def test_crc8_matches_python_and_its_check_value(cyc: CCycleLib) -> None:
    assert cyc.lib.fc_crc8_j1850(b"123456789", 9) == crc.CHECK
    rng = random.Random(7)
    for n in range(0, 40):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert cyc.lib.fc_crc8_j1850(data, n) == crc.crc8_j1850(data)


# ------------------------------------------------------------------ random frames


def _pack(fields: list[tuple[int, int, int]]) -> bytearray:
    """(value, start, bits) little-endian into 8 bytes (two's complement wraps)."""
    value = 0
    for v, start, bits in fields:
        value |= (v & ((1 << bits) - 1)) << start
    return bytearray(value.to_bytes(8, "little"))


SPECIAL_POS = [0, 1, -1, (1 << 23) - 1, -(1 << 23) + 1, -(1 << 23)]  # the last: out of range
WORD24 = st.one_of(st.sampled_from(SPECIAL_POS), st.integers(-(1 << 23), (1 << 23) - 1))


@st.composite
def frame_spec(draw: st.DrawFn) -> dict:
    kind = draw(st.sampled_from(["feedback"] * 5 + ["status"] * 3 + ["own", "unknown"]))
    return {
        "kind": kind,
        "own_id": draw(st.sampled_from(sorted(OWN))),
        "unknown_id": draw(st.integers(0, 0x7FF).filter(lambda i: i not in IDS)),
        "delta": draw(st.sampled_from([1] * 6 + [0, 2, 3, 7, 8, 9, 15, 127, 128, 129, 255])),
        "pos": draw(WORD24),
        "vel": draw(WORD24),
        "mode": draw(st.sampled_from([0, 1, 1, 1, 2, 3, 4, 9, 15])),
        "flt": draw(st.integers(0, 0xFFF)),
        "stray": draw(st.sampled_from([0] * 8 + [1 << 4, 1 << 20, 1 << 39, 1 << 44, 1 << 47])),
        "bad_crc": draw(st.sampled_from([False] * 7 + [True])),
        "len": draw(st.sampled_from([8] * 12 + [0, 1, 7])),
        "dlc": draw(st.sampled_from([None] * 12 + [0, 7, 9, 15])),
        "flag": draw(st.sampled_from([None] * 14 + ["extended", "remote", "error", "fd"])),
        "take_flags": draw(st.booleans()),
    }


def build_message(spec: dict, counters: dict[int, int]) -> can.Message:
    """The frame a spec describes; counters run on from the previous frame of the ID."""
    if spec["kind"] == "feedback":
        fid, mod = frames.FEEDBACK_ID, 256
    elif spec["kind"] == "status":
        fid, mod = frames.DRIVE_STATUS_ID, 16
    else:
        fid = spec["own_id"] if spec["kind"] == "own" else spec["unknown_id"]
        mod = 16
    counter = (counters.get(fid, 0) + spec["delta"]) % mod
    counters[fid] = counter
    if fid == frames.FEEDBACK_ID:
        data = _pack([(spec["pos"], 0, 24), (spec["vel"], 24, 24), (counter, 48, 8)])
    else:
        data = _pack([(spec["mode"], 0, 4), (spec["flt"], 8, 12), (counter, 40, 4),
                      (counter * 3, 48, 8)])
        data = bytearray((int.from_bytes(data, "little") | spec["stray"]).to_bytes(8, "little"))
    data[7] = crc.frame_crc(fid, data) ^ (0x5A if spec["bad_crc"] else 0)
    payload = bytes(data[: spec["len"]])
    flag = spec["flag"]
    return can.Message(arbitration_id=fid | (0x1000_0000 if flag == "extended" else 0),
                       data=payload, dlc=spec["dlc"] if spec["dlc"] is not None else len(payload),
                       is_extended_id=flag == "extended", is_remote_frame=flag == "remote",
                       is_error_frame=flag == "error", is_fd=flag == "fd", check=False)


def python_verdict(rx: Receiver, msg: can.Message) -> str | None:
    own_before = rx.stats.ignored_own
    rx.last_reject = None
    got = rx.receive(msg)
    if got is not None:
        return None
    return "own" if rx.stats.ignored_own > own_before else rx.last_reject


def _c_rejected(c: CRx) -> dict[str, int]:
    return {VERDICTS[i]: n for i, n in enumerate(c.rejected) if n and VERDICTS[i]}


@SETTINGS
@given(st.lists(frame_spec(), min_size=1, max_size=60))
def test_c_receiver_decides_as_the_python_receiver(cyc: CCycleLib, specs: list[dict]) -> None:
    """Bad CRC, wrong DLC / remote / FD / error frames, extended and unknown IDs, own IDs,
    out-of-range raw values, reserved bits, repeated, skipped and older counters: C and
    Python agree on every frame (decision, reason, decoded words, lost frames) and on the
    fault flags raised since the last take."""
    py = Receiver("controller", OWN, QUIET)
    c = CRx()
    cyc.lib.fc_rx_init(ctypes.byref(c))
    counters: dict[int, int] = {}
    for i, spec in enumerate(specs):
        msg = build_message(spec, counters)
        want = python_verdict(py, msg)
        info = CRxInfo()
        got = VERDICTS[cyc.lib.fc_rx_frame(ctypes.byref(c), ctypes.byref(to_c(msg)),
                                           ctypes.byref(info))]
        assert got == want, (i, spec, msg)
        if want is None:  # accepted: the decoded frame is the same
            frame = frames.decode_can(msg)
            if isinstance(frame, frames.Feedback):
                assert (info.position, info.velocity, info.tick) == (
                    round(frame.position * 2**21), round(frame.velocity * 2**21), frame.tick)
            else:
                assert isinstance(frame, frames.Status)
                assert (info.mode, info.faults, info.alive, info.tick) == (
                    frame.mode.value, frame.faults.value, frame.alive, frame.tick)
        s = py.stats
        assert (c.received, c.accepted, c.ignored_own, c.lost, c.skips) == (
            s.received, s.accepted, s.ignored_own, s.lost, s.skips)
        assert _c_rejected(c) == s.rejected
        if spec["take_flags"]:
            assert cyc.lib.fc_rx_take_flags(ctypes.byref(c)) == py.take_flags().value
    assert cyc.lib.fc_rx_take_flags(ctypes.byref(c)) == py.take_flags().value


BASE = {"kind": "feedback", "own_id": frames.FORCE_CMD_ID, "unknown_id": 0x123, "delta": 1,
        "pos": 1000, "vel": -20, "mode": 1, "flt": 0, "stray": 0, "bad_crc": False,
        "len": 8, "dlc": None, "flag": None, "take_flags": False}
#: one frame of each class after a good FEEDBACK and DRIVE_STATUS, and its verdict
CLASSES = [({}, None), ({"kind": "own"}, "own"), ({"kind": "unknown"}, "UnknownId"),
           ({"flag": "extended"}, "UnknownId"), ({"flag": "error"}, "NotClassicCan"),
           ({"flag": "fd"}, "NotClassicCan"), ({"flag": "remote"}, "WrongDlc"),
           ({"len": 7}, "WrongDlc"), ({"dlc": 9}, "WrongDlc"), ({"bad_crc": True}, "BadCrc"),
           ({"kind": "status", "stray": 1 << 20}, "ReservedBits"),
           ({"pos": -(1 << 23)}, "OutOfRange"), ({"kind": "status", "mode": 9}, "OutOfRange"),
           ({"delta": 0}, "Repeated"), ({"kind": "status", "delta": 0}, "Repeated"),
           ({"delta": 200}, "Older"), ({"kind": "status", "delta": 9}, "Older"),
           ({"delta": 5}, None)]


@pytest.mark.parametrize(("change", "verdict"), CLASSES,
                         ids=[str(v) + "-" + "-".join(f"{k}={x}" for k, x in c.items())
                              for c, v in CLASSES])
def test_each_class_of_frame_gets_its_verdict(cyc: CCycleLib, change: dict,
                                              verdict: str | None) -> None:
    """The classes the property test draws from, one by one: the generator's frames mean
    what they say, in Python and in C."""
    py = Receiver("controller", OWN, QUIET)
    c = CRx()
    cyc.lib.fc_rx_init(ctypes.byref(c))
    counters: dict[int, int] = {}
    specs = [BASE, {**BASE, "kind": "status"}, {**BASE, **change}]
    got = []
    for spec in specs:
        msg = build_message(spec, counters)
        got.append((python_verdict(py, msg), VERDICTS[cyc.lib.fc_rx_frame(
            ctypes.byref(c), ctypes.byref(to_c(msg)), None)]))
    assert got == [(None, None), (None, None), (verdict, verdict)]


def test_lib_path_is_the_build(cyc: CCycleLib) -> None:
    assert Path(cyc.step.path).name == "libfc.so" and cyc.cycle_size > 0


# ------------------------------------------------------------------ golden frame vectors

FRAME_VECTORS = sorted((FIRMWARE_DIR / "frame_vectors").glob("*.csv"))
COMPILERS = [cc for cc in ("gcc", "clang") if shutil.which(cc)]


@pytest.fixture(scope="module", params=COMPILERS)
def cycle_build(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
                ) -> Path:
    out = tmp_path_factory.mktemp(f"fc_cycle_{request.param}")
    res = subprocess.run(["make", "-C", str(FIRMWARE_DIR), f"BUILD={out}",
                          f"CC={request.param}", f"{out}/cycle_replay",
                          f"{out}/cycle_replay_san"], capture_output=True, text=True,
                         check=False)
    assert res.returncode == 0 and "warning" not in (res.stdout + res.stderr).lower(), \
        res.stdout + res.stderr
    return out


def _golden(path: Path) -> str:
    return "".join(ln for ln in path.read_text().splitlines(keepends=True)
                   if not ln.startswith("#"))


@pytest.mark.parametrize("vec", FRAME_VECTORS, ids=[v.stem for v in FRAME_VECTORS])
def test_host_cycle_replay_equals_the_python_node(cycle_build: Path, vec: Path) -> None:
    """Frames in, frames out of the Python node (lockstep, invalid frames injected, a
    latched fault at the end): fc_cycle sends the same bytes in every period, also
    under UBSan + ASan."""
    for binary in ("cycle_replay", "cycle_replay_san"):
        res = subprocess.run([str(cycle_build / binary), str(vec)], capture_output=True,
                             text=True, check=False, timeout=120)
        assert res.returncode == 0 and res.stderr == "", res.stderr
        assert res.stdout == _golden(vec)


def test_frame_vectors_cover_rejections_and_faults() -> None:
    """The golden runs hold what they are for: every class of invalid frame, a lost
    frame, and a latched fault commanding zero force afterwards."""
    text = "".join(p.read_text() for p in FRAME_VECTORS)
    py = Receiver("controller", OWN, QUIET)
    for line in text.splitlines():
        if line.startswith("rx,"):
            fid, dlc, n, flags, hexdata = line.split(",")[1:]
            py.receive(can.Message(arbitration_id=int(fid), dlc=int(dlc),
                                   data=bytes.fromhex(hexdata)[: int(n)],
                                   is_extended_id=bool(int(flags) & 1),
                                   is_remote_frame=bool(int(flags) & 2),
                                   is_error_frame=bool(int(flags) & 4),
                                   is_fd=bool(int(flags) & 8), check=False))
    assert set(py.stats.rejected) >= {"BadCrc", "WrongDlc", "OutOfRange", "ReservedBits",
                                      "UnknownId", "NotClassicCan", "Repeated", "Older"}
    assert py.stats.lost >= 1 and py.stats.ignored_own >= 1
    for fault in (frames.Fault.PEER_FAULT, frames.Fault.LIMIT_FORCE,
                  frames.Fault.LIMIT_VELOCITY, frames.Fault.LIMIT_POSITION):
        assert any(f"tx,{frames.CTRL_STATUS_ID}," in ln and frames.decode(
            frames.CTRL_STATUS_ID, bytes.fromhex(ln.split(",")[5]), 8).faults & fault
            for ln in text.splitlines())


def test_cycle_replay_rejects_bad_files(cycle_build: Path, tmp_path: Path) -> None:
    good = _golden(FRAME_VECTORS[0]).splitlines()
    cases = {"no_limits": good[0] + "\nperiod,0\n",
             "rx_outside_period": "\n".join(good[:2]) + "\nrx,16,8,8,0,0011223344556677\n",
             "bad_hex": "\n".join(good[:3]) + "\nrx,16,8,8,0,00112233445566zz\n",
             "missing_ref": "\n".join(good[:3]) + "\n" + next(
                 ln for ln in good if ln.startswith("rx,16,8,8,0,")) + "\n"}
    for name, text in cases.items():
        f = tmp_path / f"{name}.csv"
        f.write_text(text)
        res = subprocess.run([str(cycle_build / "cycle_replay"), str(f)], capture_output=True,
                             text=True, check=False)
        assert res.returncode == 2 and res.stderr.startswith("replay: line"), (name, res)


# ------------------------------------------------------------------ stale (periods)


def _decode_tx(f: CFrame) -> object:
    return frames.decode(f.id, bytes(f.data[: f.len]), f.dlc)


@pytest.mark.parametrize("invalid", [False, True], ids=["silent", "invalid_feedback"])
def test_stale_feedback_latches_after_stale_cycles_periods(cyc: CCycleLib,
                                                           invalid: bool) -> None:
    """FEEDBACK_STALE after `stale_cycles` periods without a valid FEEDBACK (rejected
    ones do not count): CTRL_STATUS at once, FAULT, then zero force when feedback
    returns and a CTRL_STATUS every 10 periods while it does not."""
    golden = parse_vectors(sorted((FIRMWARE_DIR / "vectors").glob("*.csv"))[0].read_text())
    params = cyc.step.params(golden.params)
    d = Limits()
    lim = limit_words(d.x_min, d.x_max, d.v_max, d.force, stale_cycles=10)
    mem = ctypes.create_string_buffer(cyc.cycle_size)
    cyc.lib.fc_cycle_init(mem, ctypes.byref(params), ctypes.byref(lim))
    ref = REF_FN(lambda user, tick, inp: None)  # nominal reference 0 (words preset 0)
    tx = (CFrame * 16)()

    def period(k: int, send: bool) -> list[object]:
        fb = frames.encode_feedback(frames.Feedback(0.0, 0.0, k))
        data = bytearray(fb.data)
        if not send and invalid:
            data[7] ^= 1  # bad CRC: rejected, not feedback
        rx = (CFrame * 1)(to_c(can.Message(arbitration_id=fb.arbitration_id, data=bytes(data),
                                          is_extended_id=False)))
        n = cyc.lib.fc_cycle(mem, rx, 1 if (send or invalid) else 0, 0, ref, None, tx, 16)
        return [_decode_tx(tx[i]) for i in range(n)]

    for k in range(3):
        out = period(k, True)
        assert isinstance(out[0], frames.ForceCommand), out
        assert not any(isinstance(o, frames.Status) for o in out), out  # no fault
    quiet = [period(k, False) for k in range(3, 3 + 10)]
    assert all(not o for o in quiet[:9]), quiet[:9]  # 9 periods: nothing yet
    (status,) = quiet[9]  # the 10th period without valid feedback: latched, reported
    assert isinstance(status, frames.Status) and status.mode is frames.Mode.FAULT
    assert status.faults & frames.Fault.FEEDBACK_STALE
    heartbeats = [o for k in range(13, 13 + 30) for o in period(k, False)]
    assert len(heartbeats) == 3 and all(isinstance(h, frames.Status) for h in heartbeats)
    back = period(43, True)
    cmd = back[0]
    assert isinstance(cmd, frames.ForceCommand) and cmd.force == 0.0 and cmd.tick == 43
