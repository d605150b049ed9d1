"""The rejection log every receive side shares (`controller.bus.rejects`)."""

from __future__ import annotations

import logging

import pytest

from controller.bus.rejects import RejectLog


def test_the_first_n_of_each_reason_are_logged_then_only_counted(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger="t.rejects")
    r = RejectLog(logging.getLogger("t.rejects"), "controller", limit=3)
    for i in range(5):
        r.reject("WrongDlc", f"frame {i}")
    r.reject("BadSync", "SYNC of 2 bytes")
    lines = [rec.getMessage() for rec in caplog.records]
    assert lines == ["controller: rejected frame 0 [WrongDlc]",
                     "controller: rejected frame 1 [WrongDlc]",
                     "controller: rejected frame 2 [WrongDlc]",
                     "controller: further WrongDlc messages suppressed (counted)",
                     "controller: rejected SYNC of 2 bytes [BadSync]"]
    assert r.stats.rejected == {"WrongDlc": 5, "BadSync": 1} and r.stats.rejected_total == 6
    assert r.suppressed == {"WrongDlc": 2}
