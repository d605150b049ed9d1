"""The commands the README shows, as the tests that run them see them.

`readme_commands` extracts every shell line of the README's ``sh`` blocks (continuations
joined, comments dropped) and every inline ``friction-hil ...``, ``python -m ...`` and
``make ...`` span that is a command line (not ``...`` or a bare entry-point name).
`shortened` makes a command quick to run (durations cut, the one-case reproduce), keeping
its options otherwise as shown; `argv` turns it into an argv for this interpreter. A
README command no test knows is an error of the test that meets it.
"""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
#: Names of the entry points as prose mentions them (not command lines of their own).
ENTRY_POINTS = ("python -m controller", "python -m controller run", "python -m plant_emulator",
                "python -m controller probe")


def _sh_lines(block: str) -> list[str]:
    lines, current = [], ""
    for raw in block.splitlines():
        line = raw.rstrip()
        if line.endswith("\\"):
            current += line[:-1] + " "
            continue
        current += line
        code = current.split("#", 1)[0].strip() if not current.lstrip().startswith("#") \
            else ""
        if code:
            lines.append(" ".join(code.split()))
        current = ""
    return lines


def readme_commands(text: str | None = None) -> list[str]:
    """Every command the README shows, in order, each once."""
    text = README.read_text() if text is None else text
    found: list[str] = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        found += _sh_lines(block)
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for span in re.findall(r"`((?:friction-hil|python -m|make) [^`]+)`", prose):
        cmd = " ".join(span.split())
        if not cmd.endswith("...") and cmd not in ENTRY_POINTS:
            found.append(cmd)
    out: list[str] = []
    for cmd in found:
        if cmd not in out:
            out.append(cmd)
    return out


def expand_optional(cmd: str) -> list[str]:
    """``a [--x] [--y] b`` -> the command without and with all bracketed options."""
    if "[" not in cmd:
        return [cmd]
    bare = " ".join(re.sub(r"\[[^\]]*\]", "", cmd).split())
    full = " ".join(cmd.replace("[", "").replace("]", "").split())
    return [bare, full]


def shortened(cmd: str, duration: float = 1.0) -> str:
    """Durations cut to `duration` (sweep durations to a fifth); reproduce runs one case."""
    cmd = re.sub(r"--duration \S+", f"--duration {duration:g}", cmd)
    cmd = re.sub(r"--sweep-duration \S+", f"--sweep-duration {duration / 5:g}", cmd)
    if cmd.startswith("friction-hil reproduce") and "--only" not in cmd:
        cmd += " --only t1_pid"
    if cmd.startswith("friction-hil compare") and "--sweep" in cmd \
            and "--sweep-duration" not in cmd:
        cmd += f" --sweep-duration {duration / 5:g}"
    return cmd


def argv(cmd: str) -> list[str]:
    """The argv for this interpreter: ``friction-hil`` and ``python`` as sys.executable."""
    words = shlex.split(cmd)
    if words[0] == "friction-hil":
        return [sys.executable, "-m", "controller.cli.main", *words[1:]]
    if words[0] in ("python", "python3"):
        return [sys.executable, *words[1:]]
    return words


#: How `make bench`'s scripts are shortened (their own options).
BENCH_SHORT = {"bench_plant.py": ["--duration", "2"],
               "bench_sweep.py": ["--duration", "1", "--sizes", "64,256"],
               "bench_step.py": ["--steps", "300", "--c-steps", "30000"],
               "bench_codec.py": ["--frames", "200"],
               "bench_hil.py": ["--duration", "1"], "bench_canopen_pdo.py": ["--seconds", "1"],
               "bench_thesis_cia402.py": ["--duration", "0.5"],
               "bench_rt_ratio.py": ["--duration", "1"]}
#: `make bench`'s scripts that need a CAN bus (tests/hil/test_readme_hil.py runs them).
BENCH_ON_A_BUS = ("bench_hil.py", "bench_canopen_pdo.py", "bench_thesis_cia402.py",
                  "bench_rt_ratio.py")


def make_lines(repo: Path, target: str) -> list[str]:
    """The commands `make TARGET` runs (``make -n``), without the venv set-up."""
    import subprocess

    res = subprocess.run(["make", "--no-print-directory", "-C", str(repo), "-n", target],
                         capture_output=True, text=True, check=True)
    joined = res.stdout.replace("\\\n", " ")
    return [" ".join(line.split()) for line in joined.splitlines()
            if line.strip() and "pip install" not in line and "-m venv" not in line
            and not line.startswith(("test -x", "touch "))]


def bench_argv(line: str) -> list[str]:
    """A `make bench` line with the interpreter of this test and its shortened options."""
    words = shlex.split(line)
    script = next(w for w in words if w.endswith(".py"))
    name = Path(script).name
    words = [w for w in words[words.index(script) + 1:]]
    for opt in BENCH_SHORT[name][::2]:  # drop the line's own value of a shortened option
        if opt in words:
            i = words.index(opt)
            del words[i:i + 2]
    return [sys.executable, script, *words, *BENCH_SHORT[name]]
