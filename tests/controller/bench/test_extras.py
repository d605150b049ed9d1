"""The optional dependencies: each extra of pyproject.toml is the one `require` names, and
a missing module (``sys.modules[name] = None`` makes its import fail) is a MissingExtra
that says which extra to install."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest

from controller.bench.extras import EXTRAS, MissingExtra, require

REPO = Path(__file__).resolve().parents[3]


def test_the_extras_are_pyprojects() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    assert set(EXTRAS) <= set(extras)
    runtime = " ".join(project["dependencies"])
    for extra, module in EXTRAS.items():
        assert module.split(".")[0] not in runtime  # optional: not a dependency
        require(extra)  # installed by `make venv`


@pytest.mark.parametrize("extra", sorted(EXTRAS))
def test_a_missing_module_names_its_extra(extra: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, EXTRAS[extra], None)
    with pytest.raises(MissingExtra) as info:
        require(extra)
    assert str(info.value) == (f"needs the [{extra}] extra: pip install "
                               f"'friction-hil[{extra}]' ({EXTRAS[extra]} is not installed)")
    assert isinstance(info.value, ImportError)
