"""``python -m controller`` (controller.cli.nodes): the node's log stays readable."""

from __future__ import annotations

import subprocess
import sys


def test_the_node_keeps_canopens_info_lines_out() -> None:
    """`python -m controller run --drive cia402` printed 53 INFO lines of the
    canopen library (`canopen.pdo.base INFO Adding Controlword ...`) for a clean run."""
    code = ("import logging\nfrom controller.cli import nodes\ntry:\n"
            "    nodes.main(['run', '--help'])\nexcept SystemExit:\n    pass\n"
            "print('LEVEL', logging.getLogger('canopen.pdo.base').getEffectiveLevel())")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert int(res.stdout.rsplit("LEVEL", 1)[1]) == 30  # WARNING and above only


def test_the_injector_refuses_bad_pacing_before_it_opens_a_bus() -> None:
    """`inject --every 0` (or a negative --start / --count, a --wait-cycle of 0): one line,
    exit 2, before any bus is opened (the interface named here does not exist)."""
    from controller.cli import nodes

    for bad in (["--every", "0"], ["--start", "-1"], ["--count", "-3"],
                ["--wait-cycle", "0"]):
        res = subprocess.run(
            [sys.executable, "-m", "controller", "inject", "--fault", "unknown",
             "--interface", "no-such-interface", *bad], capture_output=True, text=True,
            timeout=120)
        assert res.returncode == 2, (bad, res.stderr)
        assert res.stderr.strip().splitlines() == [
            f"{nodes.PROG} inject: error: --count and --start must be >= 0, --every >= 1, "
            "--wait-cycle > 0"], res.stderr


def test_a_stopped_injector_writes_what_it_sent_and_exits_1(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The harness stops an injector still waiting for loop cycles with SIGTERM: it writes
    its --sent record (here: no frame yet) and says so, exit 1."""
    import signal
    import time

    from controller.bench.fault_injector import read_sent

    ready, sent = tmp_path / "ready", tmp_path / "sent.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "inject", "--fault", "unknown", "--interface",
         "virtual", "--channel", "nothing-runs-here", "--sent", str(sent), "--ready",
         str(ready)], stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 60
    while not ready.exists() and proc.poll() is None and time.monotonic() < end:
        time.sleep(0.05)
    assert ready.exists(), proc.communicate(timeout=10)[1]
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "fault_injector: stopped after 0 frames" in err
    assert read_sent(sent) == []
