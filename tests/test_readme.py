"""Every command the README shows runs as shown (durations shortened): the offline ones
here, the ones that need a CAN bus in tests/hil/test_readme_hil.py."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

from tests.readme_commands import (
    BENCH_ON_A_BUS,
    argv,
    bench_argv,
    expand_optional,
    make_lines,
    readme_commands,
    shortened,
)

REPO = Path(__file__).resolve().parents[1]
#: Commands run on a bus (tests/hil/test_readme_hil.py) and the one that is the suite.
ON_A_BUS = ("make demo", "friction-hil hil", "python -m plant_emulator",
            "python -m controller run", "python -m controller probe",
            "python -m controller identify", "friction-hil identify --mode lockstep")
THE_SUITE = "make test"  # runs this very test: not run again from inside it
#: The Dask set-up (a scheduler, workers, a study pointed at them): tests/test_readme_dask.py
ON_A_CLUSTER = ("dask scheduler", "dask worker")
OFFLINE = ("friction-hil ", "python -m controller.bus.busload", "make lint", "make baselines",
           "make bench")  # make bench: bench_hil.py runs on the bus, the others here


def test_every_readme_command_is_run_by_a_test() -> None:
    cmds = readme_commands()
    assert "make demo" in cmds and "make test" in cmds  # the two commands stay
    unknown = [c for c in cmds if c != THE_SUITE and not c.startswith(ON_A_BUS)
               and not c.startswith(OFFLINE) and not on_a_cluster(c)]
    assert unknown == [], f"README commands no test runs: {unknown}"


def on_a_cluster(cmd: str) -> bool:
    """A command of the README's Dask set-up (run by tests/test_readme_dask.py)."""
    return cmd.startswith(ON_A_CLUSTER) or "--scheduler tcp://" in cmd


def _run(args: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          check=False)


def test_the_offline_readme_commands_run_as_shown(tmp_path: Path) -> None:
    """In the README's order, in a fresh folder (so out/ramp exists for `pe` as it would)."""
    ran = []
    for cmd in readme_commands():
        if not cmd.startswith(OFFLINE) or cmd.startswith(ON_A_BUS) or on_a_cluster(cmd):
            continue
        for variant in expand_optional(cmd):
            if variant.startswith("make "):
                target = variant.split()[1]
                shown = _run(["make", "--no-print-directory", "-C", str(REPO), "-n", target],
                             REPO).stdout
                assert shown.strip(), f"make -n {target} printed nothing"
                if target == "lint":
                    res = _run(["make", "-C", str(REPO), "lint"], REPO)
                elif target == "bench":
                    for line in make_lines(REPO, "bench"):
                        if any(script in line for script in BENCH_ON_A_BUS):
                            continue  # needs a bus: tests/hil/test_readme_hil.py
                        res = _run(bench_argv(line), REPO)
                        assert res.returncode == 0, f"{line}:\n{res.stdout}\n{res.stderr}"
                else:  # baselines: its command, written into the test's folder
                    line = shown.strip().splitlines()[-1]
                    line = re.sub(r"--out \S+", f"--out {tmp_path / 'baselines'}", line)
                    res = _run(line.split(), REPO)
            else:
                res = _run(argv(shortened(variant)), tmp_path)
            assert res.returncode == 0, f"{variant}:\n{res.stdout}\n{res.stderr}"
            if "--json" in variant.split():
                json.loads(res.stdout.strip().splitlines()[-1])
            ran.append(variant)
    assert any(c.startswith("friction-hil reproduce") for c in ran)
    assert any("--c-step" in c for c in ran) and any(c == "make baselines" for c in ran)
    assert (tmp_path / "out" / "ramp" / "trace.csv").exists()
    assert (tmp_path / "baselines" / "step" / "trace.png").exists()


@pytest.mark.parametrize("cmd", [THE_SUITE])
def test_the_suite_command_is_this_suite(cmd: str) -> None:
    """`make test` is not run from inside itself; check it runs pytest and the HIL suite."""
    shown = _run(["make", "-C", str(REPO), "-n", cmd.split()[1]], REPO).stdout
    assert "-m pytest" in shown and "tools/run_hil_tests.sh" in shown


def test_the_readme_hil_runs_stay_within_the_nodes_limits(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """The README's lockstep example (step, adaptive, fixed point) tripped LIMIT_VELOCITY at
    tick 987 (|v| = 2.0014 m/s > 2.0): at its full duration, through the wire model the
    lockstep run equals, no limit of the node may trip."""
    import argparse
    import shlex

    import numpy as np

    from controller.bench.hil_results import offline_replay
    from controller.cli.hil import add_hil_arguments, config_from_args

    for cmd in readme_commands():
        if not cmd.startswith("friction-hil hil"):
            continue
        p = argparse.ArgumentParser()
        add_hil_arguments(p)
        cfg = config_from_args(p.parse_args(shlex.split(cmd)[2:]))
        tr = offline_replay(cfg.scenario)
        lim = cfg.limits
        assert float(np.max(np.abs(tr["v_meas"]))) < lim.v_max, cmd
        assert float(np.max(np.abs(tr["u"]))) < lim.force, cmd
        assert lim.x_min < float(np.min(tr["x_meas"])) and float(np.max(tr["x_meas"])) < \
            lim.x_max, cmd
