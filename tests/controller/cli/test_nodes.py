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
