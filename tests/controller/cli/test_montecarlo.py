"""`friction-hil montecarlo` through the command line: files, the same study on any number
of workers and chunk sizes, each sample re-runnable one by one from its CSV row, and bad
input refused with one line before anything runs."""

from __future__ import annotations

import csv
import json
import shlex
from pathlib import Path

import pytest

from controller.bench.metrics import estimate_drift
from controller.bench.scenario import run_scenario
from controller.cli.main import build_parser, main
from controller.cli.scenario_args import scenario_from_args

STUDY = ["montecarlo", "--task", "step", "--controller", "adaptive", "--pe", "0.02@5",
         "--variant", "combined_5_3", "--duration", "1.5", "--samples", "9", "--seed", "1",
         "--vary", "plant.v0=normal:1.1e-3:1e-4", "--vary", "plant.alpha1=uniform:0.4:0.6",
         "--vary", "controller.gamma=lognormal:10:0.3"]


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mc") / "one"
    assert main([*STUDY, "--workers", "1", "--out", str(out)]) == 0
    return out


def test_the_files_of_a_study(study: Path) -> None:
    rows = _rows(study / "samples.csv")
    assert len(rows) == 9 and [r["sample"] for r in rows] == [str(i) for i in range(9)]
    assert list(rows[0])[:4] == ["sample", "plant.v0", "plant.alpha1", "controller.gamma"]
    assert all(r["status"] == "ok" for r in rows)
    summary = json.loads((study / "summary.json").read_text())
    assert summary["study"]["seed"] == 1 and summary["samples_ok"] == 9
    rms = sorted(float(r["rms_error_m"]) for r in rows)
    assert summary["percentiles"]["rms_error_m"]["p100"] == rms[-1]
    assert summary["worst"]["rms_error_m"][0]["rms_error_m"] == rms[-1]
    assert (study / "distributions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_same_seed_gives_the_same_study_on_any_workers(study: Path, tmp_path: Path
                                                           ) -> None:
    out = tmp_path / "two"
    assert main([*STUDY, "--workers", "2", "--chunk", "4", "--out", str(out)]) == 0
    assert (out / "samples.csv").read_text() == (study / "samples.csv").read_text()


def test_a_row_reruns_one_by_one_to_its_figures(study: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """The worst sample's command, as the CSV row gives it, reproduces the row exactly."""
    summary = json.loads((study / "summary.json").read_text())
    worst = summary["worst"]["rms_error_m"][0]["sample"]
    row = _rows(study / "samples.csv")[worst]
    words = shlex.split(row["command"])
    assert words[:2] == ["friction-hil", "simulate"]
    capsys.readouterr()
    assert main(words[1:]) == 0
    again = json.loads(capsys.readouterr().out)
    for name in ("max_abs_error_m", "rms_error_m", "stick_fraction", "max_abs_force_n",
                 "peak_force_n", "rms_error_cmd_m"):
        assert again[name] == float(row[name]), name
    assert again["plant_params"]["v0"] == float(row["plant.v0"])
    trace, _ = run_scenario(scenario_from_args(build_parser().parse_args(words[1:])))
    assert estimate_drift(trace) == float(row["estimate_drift"])
    assert float(trace["b_hat"][-1]) == float(row["b_hat_final"])


@pytest.mark.parametrize(("args", "message"), [
    (["--vary", "plant.v0=normal:1e-3"], "normal takes two numbers"),
    (["--vary", "plant.nope=normal:1:1"], "unknown plant parameter 'nope'"),
    (["--vary", "plant.v0=poisson:1:1"], "unknown distribution 'poisson'"),
    (["--vary", "plant.v0=normal:1e-3:1e-4", "--samples", "0"], "--samples must be >= 1"),
    ([], "at least one --vary"),
    (["--vary", "plant.alpha1=normal:0:1"], "must be finite and >= 0, got"),
    (["--vary", "plant.v0=normal:1e-3:1e-4", "--workers", "0"], "--workers must be >= 1"),
    (["--vary", "plant.v0=normal:1e-3:1e-4", "--chunk", "0"], "--chunk must be >= 1"),
    (["--vary", "plant.v0=normal:1e-3:1e-4", "--scheduler", "tcp://127.0.0.1:9",
      "--connect-timeout", "1"],
     "cannot reach the Dask scheduler"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bad"
    rc = main(["montecarlo", "--task", "step", "--duration", "1", "--out", str(out), *args])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (out / "samples.csv").exists()


def test_dask_is_imported_only_for_a_scheduler() -> None:
    """simulate, sweep and a local montecarlo never load dask (it costs ~1 s)."""
    import subprocess
    import sys

    code = ("import sys; from controller.cli.main import main; "
            "import controller.analysis.montecarlo, controller.bench.batch; "
            "assert main(['simulate', '--task', 'ramp', '--duration', '0.01', '--json']) == 0; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'dask', 'distributed'}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert res.stdout.strip().splitlines()[-1] == "[]"


def test_fixed_point_says_it_runs_one_by_one(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["montecarlo", "--task", "step", "--controller", "adaptive", "--arith", "fixed",
               "--duration", "0.3", "--samples", "2", "--workers", "1", "--vary",
               "plant.v0=normal:1e-3:1e-4", "--out", str(tmp_path / "fx")])
    assert rc == 0
    err = capsys.readouterr().err
    assert "every sample run one by one, not batched: fixed-point arithmetic" in err
    assert len(_rows(tmp_path / "fx" / "samples.csv")) == 2
