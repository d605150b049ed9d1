"""Interop with code nobody here wrote: the canopen library's `BaseNode402`, on an object
dictionary that `canopen.import_od` parsed from our EDS, walks the emulated CiA 402
drive (the README's command line, its own process) on the HIL bus: NMT, the PDO set-up,
cyclic synchronous torque confirmed, OPERATION ENABLED and back, position and velocity
from the TPDOs, an RPDO timeout seen as FAULT with its EMCY, `reset_from_fault`. The frame
log then reads back with python-can's reader and decodes with `controller.bus.canopen.cob` /
`controller.bus.canopen.pdo` (no cantools), equal to the drive's own record."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import canopen
from hil_helpers import REPORT, read_log

from controller.bench.hil_results import read_record
from controller.bench.processes import Session
from controller.bus.canopen import cia402, cob, eds
from controller.bus.canopen.cia402 import State, state_of
from plant_emulator.drives.cia402.device import RECORD_COLUMNS
from tests.readme_commands import argv, readme_commands

# Native only: interop with the canopen library's master is the same over any bus.

NID, MASTER = 5, 0x7F
CST = "CYCLIC SYNCHRONOUS TORQUE"


def _drive_argv(out: Path) -> list[str]:
    """The README's CiA 402 drive command, on the session's bus, files into `out`."""
    cmd = next(c for c in readme_commands()
               if c.startswith("python -m plant_emulator --drive cia402"))
    cmd = cmd.replace("--interface socketcan --channel can0", "")
    cmd = re.sub(r"--log \S+", f"--log {out / 'drive.csv'}", cmd)
    cmd = re.sub(r"--summary \S+", f"--summary {out / 'drive.json'}", cmd)
    assert f"--node-id {NID}" in cmd
    # the harness's option: the drive leaves when the master ends the session
    return [*argv(cmd)[1:], "--exit-on-session-end"]  # Session.spawn adds the interpreter


def _wait(cond, what: str, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def _until_state(node: canopen.BaseNode402, want: str, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while node.state != want:
        assert time.monotonic() < end, f"drive in {node.state}, not {want}"
        node.check_statusword(timeout=1.0)


def test_basenode402_walks_the_emulated_drive(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    period = 1.0 / hil_env.rate_hz
    od = canopen.import_od(str(eds.eds_path()), NID)
    with Session(tmp_path, hil_env.transport) as sess:
        network = canopen.Network(sess.open_bus())
        network.NOTIFIER_CYCLE = 0.1
        network.connect()
        node = canopen.BaseNode402(NID, od)
        node.sdo.RESPONSE_TIMEOUT = 10.0  # canopen's 0.3 s is a timing test on a loaded host
        network.add_node(node)
        node.TIMEOUT_SWITCH_STATE_FINAL = node.TIMEOUT_SWITCH_STATE_SINGLE = 40 * period + 1
        heard: list[int] = []
        node.nmt.add_heartbeat_callback(heard.append)
        drive = sess.spawn("drive", [*_drive_argv(tmp_path), *hil_env.rt_args()])
        beat = None
        syncing = False
        try:
            _wait(lambda: heard[:1] == [0], "the boot-up message")
            _wait(lambda: 0x7F in heard, "a PRE-OPERATIONAL heartbeat")
            node.nmt.state = "PRE-OPERATIONAL"
            node.sdo[eds.CYCLE_PERIOD].raw = round(period * 1e6)
            value, index = cia402.interpolation_period(period)
            node.sdo[eds.INTERPOLATION_PERIOD][1].raw = value
            node.sdo[eds.INTERPOLATION_PERIOD][2].raw = index
            node.sdo[eds.HEARTBEAT_CONSUMER][1].raw = MASTER << 16 | 1000
            beat = network.send_periodic(cob.heartbeat_id(MASTER), [0x05], 0.1)
            node.setup_402_state_machine()  # reads the PDO configuration by SDO
            assert {0x6041, 0x6064, 0x606C, 0x6077} <= set(node.tpdo_values)
            node.op_mode = CST
            assert node.op_mode == CST and node.sdo[eds.MODES].raw == cia402.MODE_CST
            node.nmt.state = "OPERATIONAL"
            network.sync.start(period)
            syncing = True
            node.rpdo[1]["Controlword"].raw = 0
            node.rpdo[1]["Target torque"].raw = 0
            node.rpdo[1].start(period)
            node.state = "OPERATION ENABLED"
            node.rpdo[1]["Target torque"].raw = 300  # 3 N: it breaks away and moves
            _wait(lambda: node.tpdo_values[0x606C] > 20_000, "velocity from TPDO2")
            node.rpdo[1]["Target torque"].raw = 0
            assert node.tpdo_values[0x6064] > 0 and node.tpdo_values[0x6077] in (0, 300)
            node.state = "SWITCHED ON"
            node.state = "OPERATION ENABLED"
            node.rpdo[1].stop()  # no RPDO: the RPDO timeout after 10 SYNCs
            _wait(lambda: any(e.code == cia402.ERR_RPDO_TIMEOUT for e in node.emcy.log),
                  "the EMCY of the RPDO timeout")
            assert node.emcy.log[-1].register == 0x11
            _until_state(node, "FAULT")
            assert node.sdo[eds.ERROR_CODE].raw == cia402.ERR_RPDO_TIMEOUT
            node.rpdo[1].start(period)
            node.reset_from_fault()  # fault reset, then on to OPERATION ENABLED
            assert node.state == "OPERATION ENABLED"
            assert node.emcy.log[-1].code == 0x0000  # the error reset
            node.state = "SWITCH ON DISABLED"
            node.rpdo[1].stop()
            network.sync.stop()
            syncing = False
            node.nmt.state = "PRE-OPERATIONAL"  # the session ends: the drive exits
            drive.proc.wait(30.0)
        finally:
            if beat is not None:
                beat.stop()
            if syncing:  # once: SocketCAN's broadcast manager refuses a second delete
                network.sync.stop()
            node.rpdo[1].stop()
            network.disconnect()
    assert drive.proc.returncode == 1  # it ran, and a fault reaction ran
    summary = json.loads((tmp_path / "drive.json").read_text())
    assert summary["profile"] == "cia402" and summary["end_reason"].startswith("the master")
    assert [e["code"] for e in summary["emcy"]] == [cia402.ERR_RPDO_TIMEOUT, 0]
    assert summary["sto"]["reason"] == "rpdo_timeout" and summary["final_nmt"] == \
        "PRE_OPERATIONAL"
    states = [e["state"] for e in summary["states"]]
    for a, b in [("SWITCH ON DISABLED", "READY TO SWITCH ON"),
                 ("SWITCHED ON", "OPERATION ENABLED"),
                 ("OPERATION ENABLED", "SWITCHED ON"),
                 ("OPERATION ENABLED", "FAULT REACTION ACTIVE"),
                 ("FAULT REACTION ACTIVE", "FAULT"), ("FAULT", "SWITCH ON DISABLED")]:
        assert any(states[i:i + 2] == [a, b] for i in range(len(states))), (a, b, states)
    assert summary["rx"]["rejected_total"] == 0 and summary["sdo_aborts"] == 0
    log_text = (tmp_path / "drive.log").read_text()
    assert "Traceback" not in log_text
    _check_the_frame_log(tmp_path, od, summary)


def _check_the_frame_log(out: Path, od, summary: dict) -> None:  # type: ignore[no-untyped-def]
    """frames.blf through python-can's reader, decoded with our cob / pdo codecs."""
    logged = read_log(out / "frames.blf")
    by_id: dict[int, list] = {}
    for m in logged:
        by_id.setdefault(m.arbitration_id, []).append(m)
    boot = [cob.decode_heartbeat(bytes(m.data)) for m in by_id[cob.heartbeat_id(NID)]]
    assert boot[0] is cob.NmtState.BOOT_UP and cob.NmtState.OPERATIONAL in boot
    nmt = [cob.decode_nmt(bytes(m.data)) for m in by_id[cob.NMT_ID]]
    assert [c for c, n in nmt if n == NID][-2:] == [cob.NmtCommand.START,
                                                   cob.NmtCommand.ENTER_PRE_OPERATIONAL]
    syncs = [cob.decode_sync(bytes(m.data)) for m in by_id[cob.SYNC_ID]]
    assert len(syncs) == summary["sync"]["received"] and set(syncs) == {None}
    emcy = [cob.Emcy.decode(bytes(m.data)) for m in by_id[cob.emcy_id(NID)]]
    assert [e.code for e in emcy] == [cia402.ERR_RPDO_TIMEOUT, 0]
    tpdo1, tpdo2 = (eds.codec(od, layout) for layout in eds.CST_PDOS[1:])
    t1 = [tpdo1.decode(bytes(m.data)) for m in by_id[cob.tpdo_id(1, NID)]]
    t2 = [tpdo2.decode(bytes(m.data)) for m in by_id[cob.tpdo_id(2, NID)]]
    assert len(t1) == len(t2) == summary["tx"]["TPDO1"] == summary["tx"]["TPDO2"]
    rpdo = eds.codec(od, eds.CST_PDOS[0])
    assert {rpdo.decode(bytes(m.data))[0] for m in by_id[cob.rpdo_id(1, NID)]} >= {
        0x06, 0x07, 0x0F, 0x80}
    # the TPDOs are the drive's record: tick 0 is the first TPDO in OPERATION ENABLED
    rec = read_record(out / "drive.csv")
    assert list(rec) == list(RECORD_COLUMNS)
    first = next(i for i, (sw, _x) in enumerate(t1) if state_of(sw) is
                 State.OPERATION_ENABLED)
    n = len(rec["tick"])
    scale = eds.default_scaling(od)
    assert n == summary["ticks"] and first + n == len(t1)
    for k in range(n):
        assert t1[first + k] == (int(rec["statusword"][k]), scale.increments(rec["x"][k])), k
        assert t2[first + k] == (scale.increments(rec["v"][k]),
                                 round(rec["u_applied"][k] / scale.newton_per_permille)), k
    REPORT.append(f"cia402 interop: BaseNode402 walked the drive, {n} ticks, {len(logged)} "
                  f"frames in the BLF decoded with controller.bus.canopen.cob / pdo")
