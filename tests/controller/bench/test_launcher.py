"""The preloaded fork server the harness starts its nodes from (controller/bench/launcher)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.bench import launcher

HEAVY = ("plant_emulator", "matplotlib", "scipy")


def test_the_preload_holds_no_plant_scipy_or_matplotlib() -> None:
    """A controller node forked from the server loads only what would run on a target."""
    code = ("import json, sys, importlib\n"
            f"for m in {launcher.PRELOAD!r}: importlib.import_module(m)\n"
            f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == []


def test_a_launched_module_runs_with_its_argv_env_and_log(tmp_path: Path) -> None:
    launcher.warm()
    log = tmp_path / "node.log"
    env = {"PATH": "/usr/bin:/bin", "FRICTION_HIL_PROBE": "42"}
    proc = launcher.launch(["-m", "json.tool", "--sort-keys", str(_file(tmp_path))], log, env)
    assert proc.wait(60) == 0 and proc.returncode == 0 and proc.poll() == 0
    assert json.loads(log.read_text()) == {"a": 1, "b": 2}
    probe = launcher.launch(["-m", "controller", "run", "--interface", "virtual",
                             "--task", "nope"], tmp_path / "bad.log", env)
    assert probe.wait(60) == 2  # the node's own exit code for bad input
    assert "invalid choice: 'nope'" in (tmp_path / "bad.log").read_text()


def test_a_launched_process_is_signalled_waited_and_killed(tmp_path: Path) -> None:
    proc = launcher.launch(["-m", "timeit", "-n", "1", "-r", "1", "import time",
                            "print('up', flush=True); time.sleep(60)"], tmp_path / "s.log", {})
    with pytest.raises(subprocess.TimeoutExpired):
        proc.wait(0.2)
    end = time.monotonic() + 30
    while "up" not in (tmp_path / "s.log").read_text() and time.monotonic() < end:
        time.sleep(0.02)
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == -signal.SIGTERM
    proc.kill()  # already gone: nothing happens


def test_only_module_command_lines_are_launched(tmp_path: Path) -> None:
    assert launcher.module_of(["-m", "controller", "run"]) == ("controller", ["run"])
    assert launcher.module_of(["script.py"]) is None
    with pytest.raises(ValueError, match="-m MODULE"):
        launcher.launch(["script.py"], tmp_path / "x.log", {})


def _file(tmp_path: Path) -> Path:
    path = tmp_path / "in.json"
    path.write_text('{"b": 2, "a": 1}')
    return path
