"""A HIL run that faults reports the fault, not the second half's figures (issue 16: a
demo that faulted at 4.3 s printed `30000 cycles` and `second half: max |e| 51.568 cm`)."""

from __future__ import annotations

import json
import re

import pytest

from controller.cli.hil import main_hil


def test_a_faulted_run_says_when_and_gives_the_figures_up_to_the_fault(
        hil_env, tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    """Lockstep ramp for 2 s with --force-limit 0.2 N: the PID force passes it while stuck."""
    out = tmp_path / "hil"
    rate = hil_env.rate_hz
    rc = main_hil(["--task", "ramp", "--duration", "2", "--rate", repr(rate), "--mode",
                   "lockstep", "--transport", hil_env.transport, "--force-limit", "0.2",
                   "--out", str(out), *hil_env.rt_args()])
    text = capsys.readouterr().out
    assert rc == 1, text
    m = re.search(r"FAULTED at tick (\d+) \(t = ([\d.]+) s\): (\d+) of (\d+) cycles "
                  r"controlled", text)
    assert m, text
    tick, t, controlled, n = int(m[1]), float(m[2]), int(m[3]), int(m[4])
    summary = json.loads((out / "summary.json").read_text())
    first = min(ev["tick"] for ev in summary["faults"]["controller"])
    assert tick == first == controlled and n == round(2 * rate)
    assert t == pytest.approx(tick / rate, abs=1e-3) and 0 < tick < n
    assert "second half" not in text
    assert re.search(r"up to the fault \(0 to [\d.]+ s\): max \|e\| [\d.]+ cm", text)
    assert f"controller FAULT at tick {tick}" in text
