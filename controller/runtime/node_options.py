"""A node's options as one strict JSON document, ``--config-json FILE``: what the HIL
harness writes for each node it starts (`controller.bench.profiles`) instead of
spelling the node's flags, with the records writer.

The document is ``{"format": FORMAT, "options": {DEST: VALUE, ...}}``: every key an option
of the node's command line by its argparse name (``stale_cycles`` for
``--stale-cycles``), every value of that option's type: a boolean for a switch, a
number for a float option, an integer for an int one, a string for any other (parsed
as the flag would parse it, choices checked), a list of those for a repeatable one.
Anything else is a usage error naming the key (exit 2). The options take effect where
``--config-json`` stands on the command line: a flag after it wins.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping, Sequence
from typing import Any

from controller.runtime.records import read_json, write_json

FORMAT = "friction-hil node options 1"


def write_options(path: str | os.PathLike[str], options: Mapping[str, Any]) -> None:
    """The document of `options` (argparse dest -> value), written atomically."""
    write_json(path, {"format": FORMAT, "options": dict(options)})


def _typed(action: argparse.Action, key: str, value: Any) -> Any:
    """`value` as the option's parsed value; ValueError unless it is of its type."""
    kind = action.type
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
        if ok and kind is not None:
            value = kind(value)
    if not ok:
        raise ValueError(f"{key}: {value!r} is not of the option's type")
    if action.choices is not None and value not in action.choices:
        raise ValueError(f"{key}: {value!r} is not one of {', '.join(map(str, action.choices))}")
    return value


class ConfigJson(argparse.Action):
    """``--config-json FILE``: set the document's options (see the module docstring)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None
                 ) -> None:
        path = str(values)
        try:
            doc = read_json(path)
        except (OSError, ValueError) as exc:
            parser.error(f"--config-json: cannot read {path}: {exc}")
        if not (isinstance(doc, dict) and doc.get("format") == FORMAT
                and isinstance(doc.get("options"), dict) and set(doc) == {"format", "options"}):
            parser.error(f"--config-json {path}: not a node options document ({FORMAT!r})")
        actions = {a.dest: a for a in parser._actions if a.option_strings
                   and a.dest not in ("help", "version", self.dest)}
        for key, value in doc["options"].items():
            action = actions.get(key)
            try:
                if action is None:
                    raise ValueError(f"{key}: not an option of {parser.prog}")
                if isinstance(action, argparse._StoreConstAction):  # store_true / false
                    if not isinstance(value, bool):
                        raise ValueError(f"{key}: {value!r} is not a boolean")
                    setattr(namespace, key, value)
                elif isinstance(action, argparse._AppendAction):
                    if not isinstance(value, list):
                        raise ValueError(f"{key}: {value!r} is not a list")
                    setattr(namespace, key, [*(getattr(namespace, key, None) or []),
                                             *(_typed(action, key, v) for v in value)])
                else:
                    setattr(namespace, key, _typed(action, key, value))
            except (ValueError, TypeError, argparse.ArgumentTypeError) as exc:
                parser.error(f"--config-json {path}: {exc}")


def add_config_json_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config-json", action=ConfigJson, metavar="FILE",
                        help="the node's options as one strict JSON document (what the HIL "
                             "harness writes); flags after it win")
