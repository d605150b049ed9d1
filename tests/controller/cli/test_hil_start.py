"""`friction-hil hil` that cannot start: an earlier run's results stay."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.bus.transport import socketcan_status
from controller.cli.main import main


@pytest.mark.skipif(socketcan_status()[0], reason="this kernel has SocketCAN: the run starts")
def test_a_run_without_its_bus_leaves_the_earlier_results(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """It printed `removed 14 files of an earlier run`, then the transport error, exit 2,
    and the folder was empty; now the bus is selected before anything is removed."""
    out = tmp_path / "hil"
    out.mkdir()
    earlier = {"summary.json": '{"status": "ok"}\n', "trace.csv": "t,x\n0,0\n"}
    for name, text in earlier.items():
        (out / name).write_text(text)
    assert main(["hil", "--task", "ramp", "--duration", "5", "--mode", "lockstep",
                 "--transport", "socketcan", "--no-plot", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--transport socketcan" in err and "removed" not in err
    assert {p.name: p.read_text() for p in out.iterdir()} == earlier
