"""Bad input gets one clear line before anything runs (exit 2), never a traceback; what a
first-time user sees: help on every option, --version, strict JSON, progress on a
terminal only, no citation of documents a user does not have. Each case is one the
hardening probe found."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli.main import main
from tests.controller.cli.usage_error import usage_error

REPO = Path(__file__).resolve().parents[3]


SIM = ["simulate", "--task", "ramp", "--duration", "1"]


@pytest.mark.parametrize(("extra", "expect"), [
    (["--controller", "adaptive", "--arith", "fixed", "--pe", "0.01@600"], "Nyquist"),
    (["--pe", "0.01@600"], "Nyquist"),  # float too: it ran with 13 m error before
    (["--controller", "adaptive", "--arith", "fixed", "--pe", "1e6@2"], "position range"),
    (["--pe", "1e308@1e308"], "Nyquist"),
    (["--controller", "adaptive", "--arith", "fixed",
      *(a for f in (2, 3, 4, 5, 6) for a in ("--pe", f"0.01@{f}"))], "at most 4 p.e. tones"),
    (["--controller", "adaptive", "--set", "controller.kp=1e300"], "not Hurwitz"),
    (["--controller", "adaptive", "--arith", "fixed", "--set", "controller.v0=1e-9"],
     "1/v0"),
    (["--duration", "1e12"], "needs about"),  # memory: refused, not grown without end
])
def test_simulate_refuses_before_running(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                         extra: list[str], expect: str) -> None:
    out = tmp_path / "run"
    usage_error(capsys, [*SIM, *extra, "--out", str(out)], expect)
    assert not (out / "trace.csv").exists()


def test_out_folders_that_cannot_hold_the_results(capsys: pytest.CaptureFixture[str],
                                                  tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("keep")
    usage_error(capsys, [*SIM, "--out", str(afile / "x")], "cannot create it")
    usage_error(capsys, [*SIM, "--out", "/proc/friction-hil"], "cannot create it")
    (tmp_path / "sj" / "summary.json").mkdir(parents=True)
    usage_error(capsys, [*SIM, "--out", str(tmp_path / "sj")], "summary.json there is a folder")
    deep = tmp_path / "nonexistent" / "deep" / "dir"
    usage_error(capsys, [*SIM, "--out", str(deep)], "does not exist")
    assert not (tmp_path / "nonexistent").exists()  # nothing made at the top
    assert afile.read_text() == "keep"


def test_pe_on_broken_traces(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    repeated = tmp_path / "repeated.csv"
    repeated.write_text("t,v\n0,0\n0,0\n")
    usage_error(capsys, ["pe", str(repeated)], "strictly increasing")
    cut = tmp_path / "cut.csv"
    cut.write_text("t,v\n0,0\n0.001,0.00")
    usage_error(capsys, ["pe", str(cut)], "no line end")
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("t,v\n0,0\n0.001\n")
    usage_error(capsys, ["pe", str(ragged)], "line 3 has 1 fields")


HIL = ["hil", "--task", "ramp", "--duration", "1"]


@pytest.mark.parametrize(("extra", "expect"), [
    (["--start-delay", "nan"], "--start-delay"), (["--start-delay", "-1"], "--start-delay"),
    (["--spin-us", "nan"], "--spin-us"), (["--timeout", "-1"], "--timeout"),
    (["--timeout", "nan"], "--timeout"), (["--rate", "1e6"], "2000 Hz"),
    (["--force-limit", "inf"], "force limit inf N"), (["--x-max", "10"], "x_max 10.0 m"),
    (["--v-max", "100"], "v_max 100.0 m/s"), (["--stale-cycles", "300"], "--stale-cycles"),
    (["--rt-priority", "100"], "--rt-priority must be auto or 0..99, got 100"),
    (["--rt-priority", "fifo"], "--rt-priority must be auto or 0..99, got 'fifo'"),
])
def test_hil_refuses_settings_that_cannot_work(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path, extra: list[str],
                                               expect: str) -> None:
    usage_error(capsys, [*HIL, *extra, "--out", str(tmp_path / "hil")], expect)


def _run(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                          timeout=120, check=False, cwd=REPO, env=env)


@pytest.mark.parametrize("argv", [["-m", "controller", "run", "--task", "ramp",
                                   "--duration", "1"],
                                  ["-m", "plant_emulator", "--duration", "1"]])
def test_no_interface_is_a_clear_error(argv: list[str]) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env["HOME"] = "/nonexistent"  # no ~/can.conf
    res = _run(*argv, env=env)
    assert res.returncode == 2 and "no CAN interface given" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and 'Unknown interface type "None"' not in res.stderr


@pytest.mark.parametrize("argv", [["-m", "controller", "run", "--help"],
                                  ["-m", "controller.cli.main", "hil", "--help"],
                                  ["-m", "plant_emulator", "--help"]])
def test_every_option_has_help_and_exit_codes_are_documented(argv: list[str]) -> None:
    res = _run(*argv)
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for option in ("--mode", "--stale-cycles", "--cmd-timeout-cycles", "--force-limit",
                   "--x-min", "--x-max", "--v-max"):
        if option not in text:
            continue
        after = text.split(option, 1)[1].split(" --", 1)[0]
        assert len(after.split()) > 2, f"{option} has no help: {after!r}"
    assert "exit codes: 0" in text
    assert " N " not in text.replace("NEWTON", "")  # no metavar N meaning newtons or cycles


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("friction-hil ")


def _strict(text: str) -> object:
    def reject(token: str) -> float:
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=reject)


def test_every_json_the_cli_writes_is_strict(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path) -> None:
    """`pe --design --json` printed Infinity: non-finite numbers are null, the reason
    beside them; every file and every printed object parses strictly."""
    assert main(["pe", "--design", "ramp", "--pe", "0.01@2", "--json"]) == 0
    design = _strict(capsys.readouterr().out)
    s46 = design["section_4_6"]  # type: ignore[index]
    assert s46["margins.gamma_prime"] is None and "infinity" in s46[
        "margins.gamma_prime_null_reason"]
    assert main([*SIM, "--controller", "adaptive", "--out", str(tmp_path / "s"), "--json"]) == 0
    _strict(capsys.readouterr().out)
    assert main(["compare", "--task", "ramp", "--duration", "1", "--out",
                 str(tmp_path / "c"), "--json"]) == 0
    _strict(capsys.readouterr().out)
    for path in tmp_path.rglob("*.json"):
        _strict(path.read_text())


def test_progress_on_a_terminal_only(capsys: pytest.CaptureFixture[str],
                                     tmp_path: Path) -> None:
    for argv in (["pe", "--design", "ramp", "--pe", "0.01@2"],
                 ["compare", "--task", "ramp", "--duration", "0.5", "--sweep",
                  "--sweep-duration", "0.2"],
                 ["reproduce", "--only", "t1_pid", "--out", str(tmp_path / "r")]):
        assert main([*argv, "--progress"]) == 0
        forced = capsys.readouterr().err
        assert "\r" in forced and "100%" in forced, argv
        assert main(argv) == 0  # stderr is not a terminal here
        assert "\r" not in capsys.readouterr().err, argv


def test_no_document_a_user_lacks_is_cited() -> None:
    texts = [(REPO / "README.md").read_text()]
    texts += [p.read_text() for p in (REPO / "controller").rglob("*.py")]
    texts += [_run("-m", "controller.cli.main", sub, "--help").stdout
              for sub in ("simulate", "reproduce", "sweep", "pe", "compare", "hil")]
    assert not [t for t in texts if "SPEC" in t]
    assert (REPO / "docs" / "thesis.md").is_file()
    assert "docs/thesis.md" in texts[0]


def test_a_limit_error_is_a_sentence_not_a_dataclass(capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    line = usage_error(capsys, [*HIL, "--x-min", "1", "--x-max", "0"], "x_min 1.0 m")
    assert "Limits(" not in line and math.isfinite(1.0)


# ------------------------------------------------ the node processes: outputs and limits

RUN = ["run", "--interface", "virtual", "--channel", "inputs-node", "--ignore-config",
       "--task", "ramp", "--duration", "10", "--idle-exit", "0.2"]


@pytest.mark.parametrize(("extra", "expect"), [
    (["--log", "/sys/friction-hil.csv"], "--log /sys/friction-hil.csv: cannot write there"),
    (["--summary", "/sys/friction-hil.json"],  # found at the start, not after the run
     "--summary /sys/friction-hil.json: cannot write there"),
    (["--drive", "cia402", "--node-id", "5", "--force-limit", "400"],
     "inside (0, 327.67) N, the range 0x6064 / 0x606C (int32 increments) / 0x6072"),
    (["--rt-priority", "-1"], "--rt-priority must be auto or 0..99, got -1"),
])
def test_controller_run_bad_outputs_and_limits_are_one_line(
        capfd: pytest.CaptureFixture[str], extra: list[str], expect: str) -> None:
    """Before: OSError tracebacks (--log), the summary found unwritable only after the
    run, the cia402 force-limit error citing the own profile's FORCE_CMD range."""
    _node_fails(capfd, [*RUN, *extra], expect)


def _node_fails(capfd: pytest.CaptureFixture[str], argv: list[str], expect: str) -> None:
    """``python -m controller ARGV`` (the node's entry point) exits 2 with one line."""
    from controller.cli.nodes import main as node_main

    assert node_main(argv) == 2
    err = capfd.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if "error" in ln]
    assert "Traceback" not in err and len(lines) == 1, err
    assert expect in lines[0], lines[0]


def test_a_zero_encoder_increment_is_one_line(capfd: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    """``[drive] encoder = "0 um"`` was a ZeroDivisionError in axis_config."""
    axis = tmp_path / "axis.toml"
    axis.write_text('[drive]\nprofile = "cia402"\nnode_id = 5\nencoder = "0 um"\n'
                    'rated_torque = "1 N m"\nforce_per_torque = "100 1/m"\n')
    _node_fails(capfd, [*RUN, "--config", str(axis)],
                "[drive] encoder = '0 um': one increment must be a length > 0")


@pytest.mark.parametrize("option", ["--log", "--summary"])
def test_the_drive_emulator_bad_outputs_are_one_line(
        capfd: pytest.CaptureFixture[str], option: str) -> None:
    from plant_emulator.__main__ import main as drive_main

    assert drive_main(["--drive", "cia402", "--node-id", "5", "--interface", "virtual",
                       "--channel", "inputs-drive", "--idle-exit", "0.2", option,
                       "/sys/friction-hil.out"]) == 2
    err = capfd.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if "error" in ln]
    assert "Traceback" not in err and len(lines) == 1, err
    assert f"{option} /sys/friction-hil.out: cannot write there" in lines[0]


def test_the_drive_emulator_refuses_a_priority_in_one_line(
        capfd: pytest.CaptureFixture[str]) -> None:
    from plant_emulator.__main__ import main as drive_main

    assert drive_main(["--duration", "1", "--rt-priority", "100"]) == 2
    err = capfd.readouterr().err
    assert err.strip() == ("plant_emulator: error: --rt-priority must be auto or 0..99, got "
                           "100"), err


@pytest.mark.parametrize(("extra", "expect"), [
    (["--task", "ramp"], "task 'ramp' (from docs/axis.toml) needs 605.3 mm of travel over 30 s"),
    (["--task", "step", "--x-min", "-0.5", "--x-max", "0.5"],
     "task 'step' (from docs/axis.toml) needs 1010.0 mm of travel"),
])
def test_a_task_wider_than_the_window_is_refused_before_anything_runs(
        capfd: pytest.CaptureFixture[str], extra: list[str], expect: str) -> None:
    """The shipped axis file's ramp (2 cm/s for 30 s) left its +-100 mm window at 4 s;
    now a task whose travel, p.e. included, is wider than the window is one line, exit 2,
    before the bus is opened."""
    _node_fails(capfd, ["run", "--config", "docs/axis.toml", "--interface", "virtual",
                        "--channel", "inputs-room", *extra], expect)
