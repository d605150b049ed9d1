"""The ``friction-hil`` entry point (controller.cli.main): ``--help`` lists every
subcommand without importing any of them (with every module imported, every command took
~3 s to start)."""

from __future__ import annotations

import subprocess
import sys

from controller.cli.main import COMMANDS, build_parser

HEAVY = ("numpy", "scipy", "matplotlib", "plant_emulator")


def test_help_imports_no_numpy_scipy_matplotlib() -> None:
    code = ("import sys\nfrom controller.cli.main import main\ntry:\n    main(['--help'])\n"
            "finally:\n    print('MODULES', ' '.join(sorted(sys.modules)), file=sys.stderr)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False, timeout=120)
    assert all(name in res.stdout for name in COMMANDS), res.stdout
    loaded = res.stderr.rsplit("MODULES", 1)[1].split()
    assert [m for m in loaded if m.split(".")[0] in HEAVY] == []
    assert [m for m in loaded if m.startswith("controller.cli.") and
            m.split(".")[2] in COMMANDS] == []


def test_the_listed_help_is_each_subcommands_own() -> None:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    own = {c.dest: c.help for c in sub._choices_actions}  # type: ignore[attr-defined]
    assert own == COMMANDS
