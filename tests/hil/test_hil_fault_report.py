"""A HIL run that faults reports the fault, not the second half's figures (before: a
demo that faulted at 4.3 s printed `30000 cycles` and `second half: max |e| 51.568 cm`);
the controller's log says what follows the fault as its profile does it, keeps the
canopen library's INFO lines out and ends with one closing line."""

from __future__ import annotations

import json
import re

import pytest

from controller.cli.main import main

#: What follows a latched fault, per drive profile (controller.drives.*.rearm_hint).
AFTER_FAULT = {"friction-hil": "until re-armed (SIGUSR1)", "cia402": "the session ends"}


@pytest.mark.parametrize("drive", ["friction-hil", "cia402"])
def test_a_faulted_run_says_when_and_gives_the_figures_up_to_the_fault(
        hil_env, tmp_path, capsys: pytest.CaptureFixture[str], drive: str  # type: ignore[no-untyped-def]
) -> None:
    """Lockstep ramp for 2 s with --force-limit 0.2 N: the PID force passes it while
    stuck (about 14 s on udp-loopback per profile)."""
    out = tmp_path / "hil"
    rate = hil_env.rate_hz
    rc = main(["hil", "--task", "ramp", "--duration", "2", "--rate", repr(rate), "--mode",
                   "lockstep", "--transport", hil_env.transport, "--force-limit", "0.2",
                   "--drive", drive, "--out", str(out), *hil_env.rt_args()])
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

    log = (out / "controller.log").read_text().splitlines()
    latched = [line for line in log if "LATCHED FAULT" in line]
    assert latched and AFTER_FAULT[drive] in latched[0]
    assert (drive == "cia402") == ("SIGUSR1" not in latched[0])
    assert [line for line in log if " canopen" in line and " INFO " in line] == []
    closing = [line for line in log if line.startswith("python -m controller run: ")]
    assert len(closing) == 1 and closing[0].endswith("; exit 1"), log[-5:]
    timing = log[log.index(closing[0]) - 1]  # the controller's wake-up and scheduling
    assert re.match(r"python -m controller run timing: wake-up after the feedback us p50 \d+ "
                    r"p99 \d+ p99\.9 \d+ max \d+; SCHED_", timing), timing
    assert re.search(rf": \d+ cycles at {rate:g} Hz, \d+ answered later than a period "
                     rf"\(deadline misses\), \d+ behind; faults: LIMIT_FORCE at tick "
                     rf"{tick}; exit 1$", closing[0]), closing[0]

