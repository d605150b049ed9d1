"""The check every refused command line shares: exit 2, nothing on stdout, one line on
stderr (no traceback) that says what is wrong."""

from __future__ import annotations

import pytest

from controller.cli.main import main


def usage_error(capsys: pytest.CaptureFixture[str], argv: list[str], expect: str) -> str:
    """Run `main(argv)`; assert the refusal and that its line holds `expect`; the line."""
    assert main(argv) == 2
    out = capsys.readouterr()
    assert out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.err, out.err
    assert expect in lines[0], lines[0]
    return lines[0]
