"""The controller node (controller/node.py): what its process loads, its pure parts; the
node on a bus is in tests/hil."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from controller.node import parse_overrun

HEAVY = ("plant_emulator", "matplotlib", "scipy")
PROBE = """
import json, runpy, sys, time
t0 = time.perf_counter()
sys.argv = ["controller", "run", "--interface", "virtual", "--channel", "node-import",
            "--ignore-config", "--task", "ramp", "--controller", "adaptive", *sys.argv[1:],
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


@pytest.mark.parametrize("extra", [[], ["--arith", "fixed", "--pe", "0.01@2"]])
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


def test_overrun_spec_parses_and_names_bad_input() -> None:
    assert parse_overrun("120:6000") == (120, 6000)
    for bad in ("120", "a:1", "1:2:3", "-1:100", "5:0"):
        with pytest.raises(ValueError, match="overrun"):
            parse_overrun(bad)
