"""``--config-json``: a node's options as one strict JSON document
(`controller.runtime.node_options`): typed, every key an option, flags after it win."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from controller.runtime.node_options import FORMAT, add_config_json_argument, write_options


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="node")
    add_config_json_argument(p)
    p.add_argument("--rate", type=float)
    p.add_argument("--stale-cycles", type=int)
    p.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--lockstep", action="store_true")
    p.add_argument("--ready", type=Path)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    return p


def test_the_document_sets_each_option_as_its_flag_would(tmp_path: Path) -> None:
    doc = tmp_path / "o.json"
    write_options(doc, {"rate": 250, "stale_cycles": 7, "mode": "lockstep", "lockstep": True,
                        "ready": "r", "overrides": ["plant.m=2.0"]})
    a = parser().parse_args(["--config-json", str(doc), "--set", "plant.b=1.0"])
    b = parser().parse_args(["--rate", "250", "--stale-cycles", "7", "--mode", "lockstep",
                             "--lockstep", "--ready", "r", "--set", "plant.m=2.0", "--set",
                             "plant.b=1.0"])
    assert {k: v for k, v in vars(a).items() if k != "config_json"} == \
        {k: v for k, v in vars(b).items() if k != "config_json"}
    assert isinstance(a.rate, float) and isinstance(a.ready, Path)
    assert parser().parse_args(["--config-json", str(doc), "--rate", "100"]).rate == 100.0


@pytest.mark.parametrize(("options", "message"), [
    ({"rat": 1.0}, "rat: not an option of node"),
    ({"rate": "250"}, "rate: '250' is not of the option's type"),
    ({"stale_cycles": True}, "stale_cycles: True is not of the option's type"),
    ({"stale_cycles": 7.5}, "stale_cycles: 7.5 is not of the option's type"),
    ({"mode": "fast"}, "mode: 'fast' is not one of realtime, lockstep"),
    ({"lockstep": 1}, "lockstep: 1 is not a boolean"),
    ({"overrides": "plant.m=2"}, "overrides: 'plant.m=2' is not a list"),
])
def test_a_key_or_a_value_that_is_not_the_options_is_a_usage_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], options: dict[str, object],
        message: str) -> None:
    doc = tmp_path / "o.json"
    write_options(doc, options)
    with pytest.raises(SystemExit) as exc:
        parser().parse_args(["--config-json", str(doc)])
    assert exc.value.code == 2
    assert f"node: error: --config-json {doc}: {message}" in capsys.readouterr().err


@pytest.mark.parametrize("text", [
    f'{{"format": "{FORMAT}", "options": {{"rate": NaN}}}}',  # not strict JSON
    '{"options": {"rate": 1.0}}',  # no format
    f'{{"format": "{FORMAT}", "options": {{}}, "extra": 1}}',
    "[1, 2]",
])
def test_a_file_that_is_not_a_strict_options_document_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str) -> None:
    doc = tmp_path / "o.json"
    doc.write_text(text)
    with pytest.raises(SystemExit) as exc:
        parser().parse_args(["--config-json", str(doc)])
    assert exc.value.code == 2 and "--config-json" in capsys.readouterr().err
