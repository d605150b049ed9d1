"""``--c-cycle`` (the node on the firmware's C frame layer) is refused, one line and exit
2 before a bus opens or anything is built, outside the combination it runs in: this
project's frames, the fixed-point adaptive step, lockstep, the run node; the same for
``friction-hil hil``. (The run itself: tests/hil/test_hil_c_cycle.py.)"""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.bench.profiles import HilConfig
from controller.cli.nodes import main as node_main
from controller.node import Limits
from tests.controller.cli.usage_error import usage_error

RUN = ["run", "--interface", "virtual", "--channel", "c-cycle-args", "--ignore-config",
       "--task", "step", "--duration", "0.1", "--idle-exit", "0.1", "--c-cycle"]
FIXED = ["--controller", "adaptive", "--arith", "fixed"]


@pytest.mark.parametrize(("extra", "expect"), [
    ([*FIXED], "--c-cycle needs --lockstep"),
    (["--lockstep"], "--c-cycle needs --controller adaptive --arith fixed"),
    (["--lockstep", "--controller", "adaptive"], "--controller adaptive --arith fixed"),
    (["--lockstep", *FIXED, "--drive", "cia402", "--node-id", "5"],
     "--c-cycle needs --drive friction-hil, not cia402"),
])
def test_run_refuses_c_cycle_outside_its_combination(capfd: pytest.CaptureFixture[str],
                                                     extra: list[str], expect: str) -> None:
    assert node_main([*RUN, *extra]) == 2  # (capfd: the node's faulthandler needs a fd)
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m controller run: error: "), err
    assert expect in err[0], err


def test_identify_refuses_c_cycle(capfd: pytest.CaptureFixture[str]) -> None:
    argv = ["identify", "--interface", "virtual", "--channel", "c-cycle-args",
            "--ignore-config", "--lockstep", *FIXED, "--c-cycle", "--idle-exit", "0.1"]
    assert node_main(argv) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--c-cycle is for python -m controller run" in err[0], err


@pytest.mark.parametrize(("extra", "expect"), [
    ([*FIXED], "--c-cycle needs --mode lockstep"),
    (["--mode", "lockstep"], "--c-cycle needs --controller adaptive --arith fixed"),
    (["--mode", "lockstep", *FIXED, "--drive", "cia402"], "--c-cycle needs --drive "
                                                          "friction-hil"),
])
def test_hil_refuses_c_cycle_outside_its_combination(capsys: pytest.CaptureFixture[str],
                                                     tmp_path: Path, extra: list[str],
                                                     expect: str) -> None:
    usage_error(capsys, ["hil", "--task", "step", "--duration", "0.1", "--c-cycle", *extra,
                          "--out", str(tmp_path / "hil")], expect)
    assert not (tmp_path / "hil").exists() or not any((tmp_path / "hil").iterdir())


def test_hil_passes_c_cycle_to_the_controller() -> None:
    from controller.bench.profiles import controller_options
    from tests.hil.hil_helpers import scenario

    s = scenario("--task", "step", *FIXED, "--duration", "0.1")
    cfg = HilConfig(s, "lockstep", limits=Limits(), c_cycle=True)
    assert controller_options(cfg)["c_cycle"] is True
    assert "c_cycle" not in controller_options(HilConfig(s, "lockstep"))
