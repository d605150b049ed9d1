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
