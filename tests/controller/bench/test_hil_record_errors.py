"""A node whose record stopped (disk full) is named in the harness' summary.json."""

from __future__ import annotations

from pathlib import Path

from controller.bench.processes import record_errors
from controller.runtime.records import write_json


def test_record_errors_name_the_node_the_cause_and_the_file(tmp_path: Path) -> None:
    why = f"ENOSPC (No space left on device) writing {tmp_path / 'drive.csv'}"
    write_json(tmp_path / "drive.json", {"node": "drive", "record_error": why})
    write_json(tmp_path / "controller.json", {"node": "controller", "record_error": None})
    assert record_errors(tmp_path) == {"drive": why}


def test_missing_or_broken_node_summaries_name_nothing(tmp_path: Path) -> None:
    assert record_errors(tmp_path) == {}
    (tmp_path / "controller.json").write_text("{not json")
    (tmp_path / "drive.json").write_text("[1, 2]")
    assert record_errors(tmp_path) == {}
