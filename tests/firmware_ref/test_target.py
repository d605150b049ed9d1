"""firmware_ref on Cortex-M targets (M4, M3, M0+) in qemu-system-arm: warning-free thumb
soft-float builds, every golden vector replayed bit for bit as on the host, and the
footprint budgets of the cyclic path (static stack, text) as a regression check.

The toolchain and QEMU are installed by tools/ensure_arm_tools.sh when missing; if that
cannot be done the tests fail (they never skip)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from controller.fixed.c_step import FIRMWARE_DIR

VECTORS = sorted((FIRMWARE_DIR / "vectors").glob("*.csv"))
FRAME_VECTORS = sorted((FIRMWARE_DIR / "frame_vectors").glob("*.csv"))


def _load_measure() -> ModuleType:
    path = FIRMWARE_DIR / "target" / "measure.py"
    spec = importlib.util.spec_from_file_location("fc_target_measure", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


measure = _load_measure()
TARGETS = list(measure.TARGETS)


@pytest.fixture(scope="session")
def arm_tools() -> None:
    measure.ensure_tools()  # raises (test error) when the tools cannot be had


@pytest.fixture(scope="session")
def target_builds(arm_tools: None, tmp_path_factory: pytest.TempPathFactory
                  ) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("fc_targets")
    return {t: measure.build(t, root / t) for t in TARGETS}


Replays = dict[tuple[str, str], tuple[subprocess.CompletedProcess[str], dict[str, int]]]


def _replay_all(target_builds: dict[str, Path], vectors: list[Path], frames: bool
                ) -> Replays:
    out = {}
    for t, bdir in target_builds.items():
        for vec in vectors:
            cfile = bdir / f"cost_{'f_' if frames else ''}{vec.stem}.txt"
            res = measure.replay(t, bdir, vec, cfile, frames=frames)
            cost = measure.parse_cost(cfile.read_text()) if res.returncode == 0 else {}
            out[(t, vec.stem)] = (res, cost)
    return out


@pytest.fixture(scope="session")
def replays(target_builds: dict[str, Path]) -> Replays:
    """Every step vector on every target, once: (QEMU result, cost figures)."""
    return _replay_all(target_builds, VECTORS, frames=False)


@pytest.fixture(scope="session")
def frame_replays(target_builds: dict[str, Path]) -> Replays:
    """Every frame vector through fc_cycle on every target, once."""
    return _replay_all(target_builds, FRAME_VECTORS, frames=True)


def _costs(replays: Replays, target: str) -> list[dict[str, int]]:
    return [c for (t, _), (_, c) in replays.items() if t == target]


def _golden_text(path: Path) -> str:
    return "".join(line for line in path.read_text().splitlines(keepends=True)
                   if not line.startswith("#"))


@pytest.mark.parametrize("target", TARGETS)
def test_target_objects_call_no_float_or_libc(target_builds: dict[str, Path],
                                              target: str) -> None:
    """Soft float would show as __aeabi_f*/d* calls, libm as sin/exp: only the integer
    helpers (and struct copies) are called; no VFP instruction in the code."""
    assert measure.external_calls(target_builds[target]) <= measure.ALLOWED_CALLS
    for name in measure.SHIPPED:
        obj = target_builds[target] / name
        dis = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(obj)],
                             capture_output=True, text=True, check=True).stdout
        ops = [ln.split("\t")[1] for ln in dis.splitlines() if ln.count("\t") >= 1 and ":" in ln]
        assert ops and not [op for op in ops if op.startswith("v")], name  # VFP: v*


@pytest.mark.parametrize("vec", VECTORS, ids=[v.stem for v in VECTORS])
@pytest.mark.parametrize("target", TARGETS)
def test_target_replay_equals_host(replays: Replays, target: str, vec: Path) -> None:
    res, cost = replays[(target, vec.stem)]
    assert res.returncode == 0, res.stderr
    assert res.stdout == _golden_text(vec)
    assert cost["steps"] == _golden_text(vec).count("\nstep,")


@pytest.mark.parametrize("vec", FRAME_VECTORS, ids=[v.stem for v in FRAME_VECTORS])
@pytest.mark.parametrize("target", TARGETS)
def test_target_frame_replay_equals_host(frame_replays: Replays, target: str, vec: Path
                                         ) -> None:
    """fc_cycle on the target sends, period by period, the frames the Python node sent
    (the host's cycle_replay prints the same: tests/firmware_ref/test_cycle.py)."""
    res, cost = frame_replays[(target, vec.stem)]
    assert res.returncode == 0, res.stderr
    assert res.stdout == _golden_text(vec)
    assert cost["steps"] == _golden_text(vec).count("period,")


def test_replay_image_reports_a_bad_file(target_builds: dict[str, Path],
                                         tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("step,1,2,3,4,5\n")
    res = measure.replay("cortex-m4", target_builds["cortex-m4"], bad)
    assert res.returncode == 2 and "replay: line 1: bad step record" in res.stderr


@pytest.mark.parametrize("target", TARGETS)
def test_instruction_count_is_deterministic_and_calibrated(
        replays: Replays, target_builds: dict[str, Path], target: str) -> None:
    """Under -icount a second run counts the same instructions; 256 NOPs take ~256 x
    (board clock x 2^10 ns) ticks."""
    vec = VECTORS[0]
    _, first = replays[(target, vec.stem)]
    cfile = target_builds[target] / "again.txt"
    res = measure.replay(target, target_builds[target], vec, cfile)
    assert res.returncode == 0, res.stderr
    assert measure.parse_cost(cfile.read_text()) == first
    board_hz = {"mps2-an386": 25e6, "mps2-an385": 25e6, "microbit": 16e6}
    per_insn = board_hz[measure.TARGETS[target].machine] * 1024e-9
    net = first["tick_256nop"] - first["tick_empty"]
    assert abs(net - 256 * per_insn) <= 2
    assert 0 < first["insn_min"] <= first["insn_sum"] / first["steps"] <= first["insn_max"]


@pytest.mark.parametrize("target", TARGETS)
def test_footprint_within_budget(replays: Replays, frame_replays: Replays,
                                 target_builds: dict[str, Path], target: str) -> None:
    """Regression budgets (measure.BUDGETS) on the static worst-case stack of fc_step and
    fc_cycle and on the shipped text; the painted-stack measurement over all vectors must
    not exceed the static bound (else the call graph misses something)."""
    step = measure.combine(_costs(replays, target))
    cyc = measure.combine(_costs(frame_replays, target))
    fp = measure.footprint(target, target_builds[target], step)
    budget = measure.BUDGETS[target]
    assert 0 < step["stack_max"] <= fp.stack_step, (step, fp.chain_step)
    assert 0 < cyc["stack_max"] <= fp.stack_cycle, (cyc, fp.chain_cycle)
    assert fp.chain_step[0] == "fc_step" and fp.chain_cycle[0] == "fc_cycle"
    assert fp.stack_step <= budget["stack_step"], f"{target}: {fp} > {budget}"
    assert fp.stack_cycle <= budget["stack_cycle"], f"{target}: {fp} > {budget}"
    assert fp.text <= budget["text"], f"{target}: text {fp.text} B > {budget}"


def test_worst_stack_takes_the_deepest_chain_and_refuses_recursion(
        target_builds: dict[str, Path], tmp_path: Path) -> None:
    """Control of the stack analysis on call graphs written for it."""
    bdir = tmp_path / "g"
    bdir.mkdir()
    (bdir / "replay.elf").symlink_to(target_builds["cortex-m0plus"] / "replay.elf")

    def node(name: str, size: int) -> str:
        return f'node: {{ title: "{name}" label: "{name}\\nx.c:1:1\\n{size} bytes (static)" }}\n'

    def edge(a: str, b: str) -> str:
        return f'edge: {{ sourcename: "{a}" targetname: "{b}" }}\n'

    lmul = 'node: { title: "__aeabi_lmul" label: "__aeabi_lmul\\n<built-in>" shape : ellipse }\n'
    (bdir / "a.ci").write_text(node("fc_step", 100) + node("a", 10) + node("b", 50) + lmul
                               + edge("fc_step", "a") + edge("fc_step", "b")
                               + edge("a", "__aeabi_lmul"))
    lib = measure.leaf_frames(bdir / "replay.elf", {"__aeabi_lmul"})["__aeabi_lmul"]
    assert lib > 0
    got = measure.worst_stack(bdir)
    assert got == (max(110 + lib, 150), ["fc_step", "a", "__aeabi_lmul"] if 110 + lib > 150
                   else ["fc_step", "b"])
    (bdir / "a.ci").write_text(node("fc_step", 100) + node("a", 10) + edge("fc_step", "a")
                               + edge("a", "fc_step"))
    with pytest.raises(ValueError, match="recursion"):
        measure.worst_stack(bdir)


def test_readme_table_is_the_measured_one(replays: Replays, frame_replays: Replays,
                                          target_builds: dict[str, Path]) -> None:
    """firmware_ref/README.md's footprint table is what measure.py gives on this build."""
    rows = []
    for t in TARGETS:
        step = measure.combine(_costs(replays, t))
        rows.append((measure.footprint(t, target_builds[t], step), step,
                     measure.combine(_costs(frame_replays, t))))
    readme = (FIRMWARE_DIR / "README.md").read_text()
    start, end = measure.README_START, measure.README_END
    documented = readme[readme.index(start) + len(start):readme.index(end)]
    assert documented == measure.table(rows)
