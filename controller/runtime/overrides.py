"""Override fields of frozen dataclasses from ``NAME=VALUE`` text (CLI ``--set``, HIL config).

Values are parsed by the field's annotated type (float, int, bool, str, Literal, and
``X | None``) and applied with `dataclasses.replace`, so the dataclass' own validation
(`__post_init__`) runs on the result. Every failure is an `OverrideError` (a ValueError)
with a one-line message naming the offending item.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, Literal, TypeVar

T = TypeVar("T")

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


class OverrideError(ValueError):
    """A malformed, unknown or invalid override."""


def field_types(cls: type) -> dict[str, Any]:
    """Resolved annotation of every dataclass field of `cls`, by name (in field order)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp)


def parse_value(tp: Any, text: str) -> object:
    """Convert `text` to type `tp`; raises ValueError with a short reason."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        for allowed in typing.get_args(tp):
            if str(allowed) == text:
                return allowed
        choices = ", ".join(repr(str(a)) for a in typing.get_args(tp))
        raise ValueError(f"{text!r} is not one of {choices}")
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if type(None) in args and text.lower() == "none":
            return None
        reasons = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return parse_value(arg, text)
            except ValueError as exc:
                reasons.append(str(exc))
        raise ValueError("; ".join(reasons) or f"{text!r} is not None")
    if tp is bool:
        low = text.strip().lower()
        if low in _TRUE:
            return True
        if low in _FALSE:
            return False
        raise ValueError(f"{text!r} is not a bool (true/false)")
    if tp in (int, float):
        try:
            return tp(text)
        except ValueError:
            raise ValueError(f"{text!r} is not {'an int' if tp is int else 'a float'}") from None
    if tp is str:
        return text
    raise ValueError(f"unsupported field type {_type_name(tp)}")


def override(obj: T, changes: Mapping[str, str], scope: str = "") -> T:
    """Copy of dataclass instance `obj` with fields set from text values, validated.

    All changes go through one `dataclasses.replace`, so cross-field checks see the final
    combination. `scope` (e.g. "plant") only prefixes names in error messages.
    """
    types_ = field_types(type(obj))
    prefix = f"{scope}." if scope else ""
    parsed: dict[str, object] = {}
    for name, text in changes.items():
        if name not in types_:
            what = f"{scope} parameter" if scope else "field"
            raise OverrideError(f"unknown {what} {name!r}; valid: {', '.join(types_)}")
        try:
            parsed[name] = parse_value(types_[name], text)
        except ValueError as exc:
            raise OverrideError(f"{prefix}{name}: {exc}") from None
    try:
        return dataclasses.replace(obj, **parsed)  # type: ignore[type-var]
    except (ValueError, TypeError) as exc:
        raise OverrideError(str(exc)) from None


def split_item(item: str, scopes: Iterable[str]) -> tuple[str, str, str]:
    """Split ``SCOPE.NAME=VALUE`` into (scope, name, value text)."""
    allowed = tuple(scopes)
    form = f"{'|'.join(allowed)}.NAME=VALUE"
    key, sep, text = item.partition("=")
    scope, dot, name = key.strip().partition(".")
    if not sep or not dot or not name:
        raise OverrideError(f"override {item!r} is not {form}")
    if scope not in allowed:
        raise OverrideError(f"override {item!r}: unknown scope {scope!r}; expected {form}")
    return scope, name.strip(), text.strip()


def group_items(items: Iterable[str], scopes: Iterable[str]) -> dict[str, dict[str, str]]:
    """``SCOPE.NAME=VALUE`` items grouped by scope (later items win for a repeated name)."""
    allowed = tuple(scopes)
    grouped: dict[str, dict[str, str]] = {}
    for item in items:
        scope, name, text = split_item(item, allowed)
        grouped.setdefault(scope, {})[name] = text
    return grouped


def apply_overrides(targets: Mapping[str, Any], items: Iterable[str]) -> dict[str, Any]:
    """Apply ``SCOPE.NAME=VALUE`` items to the dataclass instances in `targets` by scope.

    E.g. ``apply_overrides({"plant": PlantParams(), "controller": ControllerParams()},
    ["plant.sigma0=2e5"])``; returns a new mapping, untouched scopes passed through.
    """
    grouped = group_items(items, targets)
    return {scope: override(obj, grouped[scope], scope) if scope in grouped else obj
            for scope, obj in targets.items()}


def assigned_values(targets: Mapping[str, Any], items: Iterable[str]) -> dict[str, object]:
    """``{"scope.name": value}`` of every field the items set, read back from `targets`
    (the result of `apply_overrides`): typed values, one entry per name, JSON-friendly."""
    grouped = group_items(items, targets)
    return {f"{scope}.{name}": getattr(targets[scope], name)
            for scope, names in grouped.items() for name in names}
