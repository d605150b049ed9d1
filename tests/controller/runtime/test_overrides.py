"""controller.runtime.overrides: typed NAME=VALUE overrides of frozen dataclasses."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Literal

import pytest

from controller.law.params import ControllerParams
from controller.runtime.overrides import (
    OverrideError,
    apply_overrides,
    assigned_values,
    field_types,
    group_items,
    override,
    parse_value,
    split_item,
)
from plant_emulator.plant.params import PlantParams

PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
CONTROLLER_FIELDS = tuple(f.name for f in dataclasses.fields(ControllerParams))

Mode = Literal["fast", "slow"]


@dataclass(frozen=True)
class Knobs:
    gain: float = 1.0
    count: int = 3
    enabled: bool = False
    label: str = "x"
    mode: Mode = "fast"
    limit: float | None = None
    tags: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.count < 0:
            raise ValueError(f"count must be >= 0, got {self.count!r}")


def test_field_types_resolves_postponed_annotations() -> None:
    types_ = field_types(PlantParams)
    assert list(types_) == list(PLANT_FIELDS)
    assert types_["sigma0"] is float
    assert types_["h_kind"] == Literal["thesis", "lugre"]


@pytest.mark.parametrize(("field", "text", "expected"), [
    ("gain", "2e5", 2e5),
    ("gain", "-0.25", -0.25),
    ("count", "7", 7),
    ("enabled", "true", True),
    ("enabled", "0", False),
    ("label", "hello world", "hello world"),
    ("mode", "slow", "slow"),
    ("limit", "none", None),
    ("limit", "12.5", 12.5),
])
def test_override_parses_by_field_type(field: str, text: str, expected: object) -> None:
    result = override(Knobs(), {field: text})
    value = getattr(result, field)
    assert value == expected
    assert type(value) is type(expected)


@pytest.mark.parametrize(("field", "text", "reason"), [
    ("gain", "abc", "'abc' is not a float"),
    ("count", "2.5", "'2.5' is not an int"),
    ("enabled", "maybe", "not a bool"),
    ("mode", "medium", "not one of 'fast', 'slow'"),
    ("limit", "abc", "not a float"),
    ("tags", "a,b", "unsupported field type"),
])
def test_bad_value_names_field_and_reason(field: str, text: str, reason: str) -> None:
    with pytest.raises(OverrideError) as err:
        override(Knobs(), {field: text}, scope="knobs")
    assert f"knobs.{field}" in str(err.value)
    assert reason in str(err.value)


def test_parse_value_literal_of_ints() -> None:
    assert parse_value(Literal[1, 2], "2") == 2
    with pytest.raises(ValueError, match="not one of"):
        parse_value(Literal[1, 2], "3")


def test_unknown_field_lists_valid_names() -> None:
    with pytest.raises(OverrideError) as err:
        override(PlantParams(), {"sigma2": "1"}, scope="plant")
    msg = str(err.value)
    assert "unknown plant parameter 'sigma2'" in msg
    for name in PLANT_FIELDS:
        assert name in msg


def test_dataclass_validation_runs() -> None:
    with pytest.raises(OverrideError, match="count must be >= 0"):
        override(Knobs(), {"count": "-1"})
    with pytest.raises(OverrideError, match=r"plant\.sigma0 must be finite and > 0"):
        override(PlantParams(), {"sigma0": "-1"})
    with pytest.raises(OverrideError, match=r"controller\.kp must be finite"):
        override(ControllerParams(), {"kp": "nan"})


def test_all_changes_validated_together() -> None:
    # alpha1_amp = 1.6 alone breaks g(v) > 0 (alpha0 + alpha1 = 1.5); with alpha0 = 2 it is fine
    with pytest.raises(OverrideError, match="alpha1_amp"):
        override(PlantParams(), {"alpha1_amp": "1.6"})
    p = override(PlantParams(), {"alpha1_amp": "1.6", "alpha0": "2"})
    assert (p.alpha0, p.alpha1_amp) == (2.0, 1.6)


def test_override_returns_new_instance_and_keeps_the_rest() -> None:
    base = PlantParams()
    p = override(base, {"sigma0": "2e5", "stribeck": "lorentz"})
    assert base.sigma0 == 1e5 and base.stribeck == "gauss"
    assert p.sigma0 == 2e5 and p.stribeck == "lorentz"
    assert p.sigma1 == base.sigma1
    assert override(base, {}) == base


@pytest.mark.parametrize("item", ["plant.sigma0", "sigma0=2e5", "plant.=3", "=3", ""])
def test_split_item_malformed(item: str) -> None:
    with pytest.raises(OverrideError, match=re.escape("is not plant|controller.NAME=VALUE")):
        split_item(item, ("plant", "controller"))


def test_split_item_unknown_scope_and_ok() -> None:
    with pytest.raises(OverrideError, match="unknown scope 'motor'"):
        split_item("motor.kp=3", ("plant", "controller"))
    assert split_item("plant.sigma0=2e5", ("plant",)) == ("plant", "sigma0", "2e5")
    assert split_item(" controller.kp = 3 ", ("controller",)) == ("controller", "kp", "3")
    assert split_item("plant.h_kind=a=b", ("plant",)) == ("plant", "h_kind", "a=b")


def test_group_items_later_wins() -> None:
    grouped = group_items(["plant.b=1", "controller.kp=2", "plant.b=3"], ("plant", "controller"))
    assert grouped == {"plant": {"b": "3"}, "controller": {"kp": "2"}}


def test_apply_overrides_by_scope() -> None:
    targets = {"plant": PlantParams(), "controller": ControllerParams()}
    items = ["plant.sigma0=2e5", "plant.h_kind=lugre"]
    out = apply_overrides(targets, items)
    assert out["plant"] == PlantParams(sigma0=2e5, h_kind="lugre")
    assert out["controller"] is targets["controller"]
    assert assigned_values(out, items) == {"plant.sigma0": 2e5, "plant.h_kind": "lugre"}
    assert apply_overrides(targets, []) == targets


def test_apply_overrides_controller_fields_and_errors() -> None:
    targets = {"plant": PlantParams(), "controller": ControllerParams()}
    out = apply_overrides(targets, ["controller.detune=-0.1", "controller.ki=0"])
    assert out["controller"].detune == -0.1 and out["controller"].ki == 0.0
    with pytest.raises(OverrideError) as err:
        apply_overrides(targets, ["controller.kpp=1"])
    assert "unknown controller parameter 'kpp'" in str(err.value)
    assert all(name in str(err.value) for name in CONTROLLER_FIELDS)
    with pytest.raises(OverrideError, match="detune must be > -1"):
        apply_overrides(targets, ["controller.detune=-1"])
