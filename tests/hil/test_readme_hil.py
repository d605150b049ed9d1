"""The README commands that need a CAN bus, run as shown (durations shortened; in the
QEMU guest the loop rate too: Python there is 16-30x slower).

CI runs them all natively (udp-loopback); the ones marked `vcan` (the demo, the node
commands, "On a real drive") also in the vcan0 guest. The benchmarks and the README's
`hil` examples run natively only: their figures are native 1 kHz ones, and the guest
covers the same runs in test_hil_cia402 / test_hil_lockstep."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.bench.processes import Session
from tests.readme_commands import argv, bench_argv, make_lines, readme_commands, shortened

REPO = Path(__file__).resolve().parents[2]


def _rate(cmd: str, hil_env) -> str:  # type: ignore[no-untyped-def]
    """In the guest, the README's rate (1 kHz default) becomes the suite's."""
    if hil_env.where != "guest":
        return cmd
    rate = hil_env.rate_hz
    cmd = re.sub(r"--rate \S+", "", cmd)
    return f"{cmd} --rate {rate:g}"


def _run(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          check=False)


def _ticks(cmd: str) -> float:
    """The ticks a ``run`` command asks for: --duration times --rate (1 kHz default)."""
    words = cmd.split()
    rate = float(words[words.index("--rate") + 1]) if "--rate" in words else 1000.0
    return float(words[words.index("--duration") + 1]) * rate


def _bus(hil_env, cmd: str) -> str:  # type: ignore[no-untyped-def]
    return f"{cmd} --transport {hil_env.transport}"


def _demo() -> str:
    demo = make_lines(REPO, "demo")[-1]
    demo = demo.replace(demo.split()[0], "friction-hil", 1)  # .venv/bin/friction-hil
    return re.sub(r"--out \S+", "--out out/demo", demo)


def _hil_examples() -> list[str]:
    cmds = [c for c in readme_commands() if c.startswith("friction-hil hil")]
    assert len(cmds) >= 3  # own frames in lockstep, CiA 402 lockstep and real time
    return cmds


@pytest.mark.vcan
def test_make_demo_runs(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    _run_hil_lines([_demo()], hil_env, tmp_path)


def test_the_readme_hil_examples_run(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    _run_hil_lines(_hil_examples(), hil_env, tmp_path)


def _run_hil_lines(cmds: list[str], hil_env, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    for cmd in cmds:
        line = _bus(hil_env, _rate(shortened(cmd, 1.0 if "lockstep" not in cmd else 0.2),
                                   hil_env))
        res = _run([*argv(line), *hil_env.rt_args()], tmp_path)
        assert res.returncode == 0, f"{line}\n{res.stdout}\n{res.stderr}"
        assert "no faults" in res.stdout, res.stdout


@pytest.mark.vcan
def test_the_two_node_commands_run_together_on_a_bus(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The README's drive emulator and controller lines, on the test bus instead of can0."""
    drive_cmd = next(c for c in readme_commands() if c.startswith("python -m plant_emulator"))
    ctrl_cmd = next(c for c in readme_commands() if c.startswith("python -m controller run"))
    with Session(tmp_path, hil_env.transport, log_frames=False) as sess:
        bus = ["--bus-config", str(sess.config)]
        procs = []
        for cmd in (ctrl_cmd, drive_cmd):  # the controller first: it answers FEEDBACK
            line = _rate(shortened(cmd, 2.0), hil_env)
            line = line.replace("--interface socketcan --channel can0", "")
            ready = tmp_path / f"{len(procs)}.ready"
            procs.append(subprocess.Popen([*argv(line), *bus, *hil_env.rt_args(), "--ready",
                                           str(ready)], cwd=tmp_path, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True))
            end = time.monotonic() + 300
            while not ready.exists() and procs[-1].poll() is None and time.monotonic() < end:
                time.sleep(0.05)
        outs = [p.communicate(timeout=600) for p in procs]
    for p, (_o, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
    assert "LATCHED FAULT" not in outs[0][1] and "SAFE TORQUE OFF" not in outs[1][1]


def _run_bench_line(line: str, hil_env, tmp_path):  # type: ignore[no-untyped-def]
    """A `make bench` line on this suite's bus (at the guest's rate there); exit 0."""
    args = bench_argv(line)
    if hil_env.where == "guest":
        i = args.index("--rate")
        args[i + 1] = repr(hil_env.rate_hz)
    res = _run([*args, "--transport", hil_env.transport, "--out", str(tmp_path / "b")], REPO)
    assert res.returncode == 0, f"{shlex.join(args)}\n{res.stdout}\n{res.stderr}"
    return res


def test_make_bench_hil_runs(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    line = next(c for c in make_lines(REPO, "bench") if "bench_hil.py" in c)
    res = _run_bench_line(line, hil_env, tmp_path)
    assert "deadline misses:" in res.stdout and "side by side" in res.stdout
    assert "cia402" in res.stdout and sys.executable


def test_make_bench_rt_ratio_runs(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The platform alone (cyclictest, or the sentinel where it is not installed), then
    both profiles with the misses beside the platform's and the ratios."""
    line = next(c for c in make_lines(REPO, "bench") if "bench_rt_ratio.py" in c)
    res = _run_bench_line(line, hil_env, tmp_path)
    lines = res.stdout.splitlines()
    assert lines[0].startswith("platform (") and " over 1 ms " in lines[0], res.stdout
    for profile in ("friction-hil", "cia402"):
        assert any(x.startswith(f"=== {profile}: misses ") for x in lines), res.stdout
    assert res.stdout.count("ratio misses / the platform's share over one period: ") == 2


def test_make_bench_canopen_pdo_runs(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    line = next(c for c in make_lines(REPO, "bench") if "bench_canopen_pdo.py" in c)
    args = [*bench_argv(line), "--transport", hil_env.transport]
    if hil_env.where == "guest":
        args += ["--rate", repr(hil_env.rate_hz)]
    res = _run(args, REPO)
    assert res.returncode == 0, f"{shlex.join(args)}\n{res.stdout}\n{res.stderr}"
    assert "canopen" in res.stdout and "direct / canopen" in res.stdout


@pytest.mark.vcan
def test_the_real_drive_commands_run_against_the_emulated_drive(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """'On a real drive': probe, then run with the axis file, against the emulated CiA 402
    drive on the test bus (--bus-config replaces the file's [bus]; the rate is the
    suite's in the guest). probe moves nothing: the drive stays in SWITCH ON DISABLED."""
    cmds = [c for c in readme_commands() if "--config docs/axis.toml" in c
            and c.split()[3] != "identify"]  # identify: test_the_commissioning_commands_run
    assert [c.split()[3] for c in cmds] == ["probe", "run"]
    with Session(tmp_path, hil_env.transport) as sess:
        # the drive idles while each command starts (half a minute and more in the guest)
        idle = ["--idle-exit", repr(2 * sess.startup_budget())]
        drive = sess.spawn("drive", ["-m", "plant_emulator", "--drive", "cia402",
                                     "--node-id", "5", "--summary",
                                     str(tmp_path / "drive.json"), *idle,
                                     "--exit-on-session-end", "--x0", "0.05",  # at +50 mm
                                     *hil_env.rt_args()])
        bus = ["--bus-config", str(sess.config)]  # a real drive's loop is real time too
        probe = cmds[0].replace("--seconds 30", "--seconds 0.5").replace("docs/", f"{REPO}/docs/")
        res = _run([*argv(probe), *bus], tmp_path, timeout=120)
        assert res.returncode == 0, res.stderr
        assert "SWITCH ON DISABLED" in res.stdout and "0x6064" in res.stdout, res.stdout
        run = _rate(shortened(cmds[1], 1.0), hil_env).replace("docs/", f"{REPO}/docs/")
        res = _run([*argv(run), *bus, *hil_env.rt_args()], tmp_path, timeout=600)
        assert res.returncode == 0, res.stderr
        assert "tick 0" in res.stderr and "LATCHED FAULT" not in res.stderr, res.stderr
        assert "disable operation, NMT pre-operational" in res.stderr
        drive.proc.wait(60)  # the session is over: the drive writes its summary
        summary = json.loads((tmp_path / "drive.json").read_text())  # the whole run
        assert summary["faults"] == 0 and summary["ticks"] >= 0.9 * _ticks(run)


def test_make_bench_thesis_cia402_runs(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    line = next(c for c in make_lines(REPO, "bench") if "bench_thesis_cia402.py" in c)
    args = [*bench_argv(line), "--transport", hil_env.transport]
    if hil_env.where == "guest":  # 1 kHz real time is beyond the guest (see conftest)
        args += ["--rate", repr(hil_env.rate_hz)]
    res = _run(args, REPO)
    assert res.returncode == 0, f"{shlex.join(args)}\n{res.stdout}\n{res.stderr}"
    assert res.stdout.count("lockstep equals the offline CST bench bit for bit: True") == 2


#: The commissioning commands shortened: the short plan of tests/hil/test_hil_identify.py.
SHORT_IDENTIFY = ["--set", "identify.n_speeds=6", "--set", "identify.ramp_rate=4.0",
                  "--set", "identify.rest=0.2", "--set", "identify.presliding_periods=3"]


def test_the_commissioning_commands_run(hil_env, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """'Commissioning an axis': the node-side identify with the axis file against the
    emulated CiA 402 drive (the thesis' plant; lockstep and the short plan so that it stays
    cheap: ~60 s), its dry run, and friction-hil identify through the HIL in lockstep
    (short plan). Native only: 1 kHz identification is beyond the guest."""
    cmds = [c for c in readme_commands() if c.startswith("python -m controller identify")]
    assert [c.split()[-1] for c in cmds] == ["--dry-run", "out/ident"]
    res = _run(argv(cmds[0].replace("docs/", f"{REPO}/docs/")), tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "the plan fits the window" in res.stdout
    with Session(tmp_path, hil_env.transport) as sess:
        sess.spawn("drive", ["-m", "plant_emulator", "--drive", "cia402", "--node-id", "5",
                             "--mode", "lockstep", "--summary", str(tmp_path / "drive.json")])
        # the axis file with its heartbeat timeouts widened: under load a 350 ms master
        # heartbeat was missed at 16 s (EMCY 0x8130: a partial report, exit 1, as documented)
        axis = tmp_path / "axis.toml"
        axis.write_text((REPO / "docs" / "axis.toml").read_text().replace(
            'heartbeat_timeout = "350 ms"', 'heartbeat_timeout = "3000 ms"'))
        cmd = cmds[1].replace("docs/axis.toml", str(axis))
        args = [*argv(cmd), "--bus-config", str(sess.config), "--lockstep", "--stale-timeout",
                "10", *SHORT_IDENTIFY]
        res = _run(args, tmp_path, timeout=900)
    assert res.returncode == 0, f"{shlex.join(args)}\n{res.stdout}\n{res.stderr}"
    out = tmp_path / "out" / "ident"
    assert (out / "identify.json").exists() and (out / "controller.csv").exists()
    doc = json.loads((out / "identify.json").read_text())
    assert abs(doc["parameters"]["m"]["value"] - 1.0) < 0.05  # the drive's default plant
    hil = [c for c in readme_commands() if c.startswith("friction-hil identify --mode")]
    assert len(hil) == 1
    args = [*argv(hil[0]), *SHORT_IDENTIFY, "--transport", hil_env.transport]
    res = _run(args, tmp_path, timeout=900)
    assert res.returncode == 0, f"{shlex.join(args)}\n{res.stdout}\n{res.stderr}"
    doc = json.loads((tmp_path / "out" / "ident-hil" / "identify.json").read_text())
    assert abs(doc["parameters"]["m"]["value"] - 7.0) < 0.35
