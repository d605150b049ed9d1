"""Tests for tools/vcan_vm.py: a QEMU guest with a real SocketCAN vcan0.

Each test boots a guest under TCG (a few seconds each; python-can's import takes a
few more there). The first run also builds the kernel kit (apt downloads).
"""

from __future__ import annotations

import importlib.util
import io
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]
TOOL = REPO / "tools" / "vcan_vm.py"


def _load_tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("vcan_vm", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("vcan_vm", module)
    spec.loader.exec_module(module)
    return module


vcan_vm = _load_tool()

pytestmark = pytest.mark.skipif(
    vcan_vm.host_has_socketcan(), reason="host has SocketCAN natively; no guest needed"
)

CAN_ROUNDTRIP = textwrap.dedent(
    """
    import can

    with can.Bus(interface="socketcan", channel="vcan0") as tx, \\
            can.Bus(interface="socketcan", channel="vcan0") as rx:
        tx.send(can.Message(arbitration_id=0x123, data=[1, 2, 3, 0xFE], is_extended_id=False))
        msg = rx.recv(timeout=10.0)
        assert msg is not None, "no frame received on vcan0"
        assert msg.arbitration_id == 0x123, hex(msg.arbitration_id)
        assert bytes(msg.data) == bytes([1, 2, 3, 0xFE]), msg.data
        assert msg.channel == "vcan0", msg.channel
    print("vcan0 roundtrip ok")
    """
)


@pytest.fixture(scope="module")
def kit() -> Path:
    return vcan_vm.prepare_kit()


def test_python_can_roundtrip_on_vcan0(kit: Path, tmp_path: Path) -> None:
    out, err = io.BytesIO(), io.BytesIO()
    rc = vcan_vm.run_in_guest(
        [sys.executable, "-c", CAN_ROUNDTRIP], tmp_path, 300, stdout=out, stderr=err, kit=kit
    )
    assert rc == 0, err.getvalue().decode(errors="replace")
    assert b"vcan0 roundtrip ok" in out.getvalue()


def test_exit_code_propagates_through_cli(kit: Path, tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, str(TOOL), "--workdir", str(tmp_path), "--timeout", "120",
         "--", "sh", "-c", "echo to-stdout; echo to-stderr >&2; exit 3"],
        capture_output=True, timeout=180, check=False,
    )  # fmt: skip
    assert res.returncode == 3, res.stderr.decode(errors="replace")
    assert res.stdout == b"to-stdout\n"
    assert b"to-stderr\n" in res.stderr


def test_workdir_is_shared_read_write(kit: Path, tmp_path: Path) -> None:
    (tmp_path / "from_host.txt").write_text("host says hi\n")
    code = (
        "import os, pathlib; "
        "text = pathlib.Path('from_host.txt').read_text(); "
        "pathlib.Path('from_guest.txt').write_text(f'{os.getcwd()}|{text}')"
    )
    rc = vcan_vm.run_in_guest([sys.executable, "-c", code], tmp_path, 120, kit=kit)
    assert rc == 0
    assert (tmp_path / "from_guest.txt").read_text() == f"{tmp_path.resolve()}|host says hi\n"


def test_hanging_guest_is_killed_at_timeout(kit: Path, tmp_path: Path) -> None:
    with pytest.raises(vcan_vm.GuestTimeout, match="killed"):
        vcan_vm.run_in_guest(["sleep", "600"], tmp_path, 6, kit=kit)


def test_cpu_quota_limits_its_processes_and_goes_away() -> None:
    """--cpu-percent 50: a cgroup with a CFS quota of half a CPU; a busy process in it is
    throttled (cpu.stat), and the group is removed afterwards."""
    with vcan_vm.cpu_quota(50) as procs:
        assert procs is not None
        group = procs.parent
        v2 = (group / "cpu.max").is_file()
        limit = ((group / "cpu.max").read_text().split() if v2 else
                 [(group / f).read_text().strip() for f in ("cpu.cfs_quota_us",
                                                            "cpu.cfs_period_us")])
        assert [int(v) for v in limit] == [vcan_vm.QUOTA_PERIOD_US // 2,
                                           vcan_vm.QUOTA_PERIOD_US]
        busy = subprocess.run(
            [sys.executable, "-c", "import time\nt = time.process_time()\n"
             "while time.process_time() - t < 0.3: pass"],
            preexec_fn=vcan_vm._preexec(0, procs), check=True)
        assert busy.returncode == 0
        stat = dict(line.split() for line in (group / "cpu.stat").read_text().splitlines())
        assert int(stat["nr_throttled"]) > 0, stat
    assert not group.exists()


def test_cpu_quota_refuses_a_share_it_cannot_give() -> None:
    with pytest.raises(vcan_vm.GuestError, match="--cpu-percent must be in"), \
            vcan_vm.cpu_quota(0):
        pass
