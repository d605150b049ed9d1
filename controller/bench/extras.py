"""The optional dependencies, by the extra of the package that installs them: matplotlib
for the figures (``[plot]``), dask.distributed for a batch on a cluster (``[cluster]``).

`require` is called where one is about to be imported (inside the function that needs
it, never at a module's top), so a command that does not need an extra runs without it,
and one that does says in one line which extra to install.
"""

from __future__ import annotations

import importlib.util

DISTRIBUTION = "friction-hil"
#: Extra -> the module it brings (as pyproject.toml's [project.optional-dependencies]).
EXTRAS = {"plot": "matplotlib", "cluster": "distributed"}


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""

    def __init__(self, extra: str, module: str) -> None:
        super().__init__(f"needs the [{extra}] extra: pip install "
                         f"'{DISTRIBUTION}[{extra}]' ({module} is not installed)")
        self.extra = extra


def require(extra: str) -> None:
    """Raise MissingExtra unless the module of `extra` (a key of EXTRAS) is installed. It
    is looked up, not imported: a check before a run loads nothing (the node processes
    stay as light as ``run``)."""
    module = EXTRAS[extra]
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent missing, a module without a spec
        found = False
    if not found:
        raise MissingExtra(extra, module)
