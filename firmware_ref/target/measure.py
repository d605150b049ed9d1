"""Build firmware_ref for the Cortex-M targets, replay golden vectors in qemu-system-arm,
and measure footprint and cost per step (the table of firmware_ref/README.md).

    python firmware_ref/target/measure.py [--build DIR] [--vectors DIR]

Per target: flash (the shipped objects' .text/.rodata/.data plus the library routines
they call, sizes from the linked image), static RAM (the firmware's own .data/.bss and
the structs its caller holds), worst-case stack of the cyclic path (the deepest call
chain of `-fcallgraph-info=su`, library leaves sized from their disassembly; the
replay's painted-stack measurement is a cross-check), and instructions per step
(SysTick under `-icount`, see target/replay_target.c) as a share of a 1 ms period at
the stated clock. QEMU counts instructions, not cycles: a real core spends more cycles
than instructions (loads, taken branches, flash wait states).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

FIRMWARE_DIR = Path(__file__).resolve().parent.parent
ROOT = FIRMWARE_DIR.parent
ENSURE = ROOT / "tools" / "ensure_arm_tools.sh"
#: -icount shift: 2^10 ns of virtual time per instruction, so SysTick (25 MHz / 16 MHz
#: board clock) ticks 25.6 / 16.4 times per instruction: one tick of read jitter is
#: far below one instruction.
ICOUNT = "shift=10,align=off,sleep=off"


@dataclass(frozen=True)
class Target:
    """A core, the QEMU board it runs on, and the clock its cost is stated at."""

    name: str
    machine: str
    clock_hz: int
    part: str

    def qemu(self, elf: Path, *args: str) -> list[str]:
        """The qemu-system-arm command running `elf` with semihosting arguments."""
        semi = ",".join(["enable=on", "target=native", "arg=replay",
                         *(f"arg={a}" for a in args)])
        return ["qemu-system-arm", "-M", self.machine, "-display", "none", "-nodefaults",
                "-icount", ICOUNT, "-semihosting-config", semi, "-kernel", str(elf)]


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("cortex-m4", "mps2-an386", 170_000_000, "STM32G4-class M4 at 170 MHz"),
    Target("cortex-m3", "mps2-an385", 64_000_000, "M3 at 64 MHz"),
    Target("cortex-m0plus", "microbit", 64_000_000, "STM32G0-class M0+ at 64 MHz"),
)}

#: Regression budgets of the cyclic path (bytes): the step's worst-case stack and the
#: .text (+.rodata: the tables) of the shipped objects. About 25 % above what they are;
#: growing past them is a decision to record here, not drift.
BUDGETS: dict[str, dict[str, int]] = {
    "cortex-m4": {"stack": 400, "text": 16_000},
    "cortex-m3": {"stack": 400, "text": 16_000},
    "cortex-m0plus": {"stack": 560, "text": 17_000},
}
#: objects that would ship in the drive's firmware
SHIPPED = ("fc.o",)
#: the cyclic entry whose deepest call chain is the worst-case stack
ROOTS = ("fc_step",)
#: library routines the shipped code may call (integer helpers and struct copies)
ALLOWED_CALLS = {"__aeabi_lmul", "__aeabi_llsl", "__aeabi_llsr", "__aeabi_lasr",
                 "memcpy", "memset", "__aeabi_memcpy", "__aeabi_memset"}


def ensure_tools() -> None:
    """Install the toolchain and QEMU if missing (tools/ensure_arm_tools.sh); raises with
    its message when that is impossible (never a silent skip)."""
    res = subprocess.run([str(ENSURE)], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{ENSURE.name} failed: {res.stderr.strip() or res.stdout}")


def build(target: str, build_dir: Path) -> Path:
    """``make -C firmware_ref TARGET=<target> BUILD=<dir>``; returns the directory."""
    cmd = ["make", "-s", "-C", str(FIRMWARE_DIR), f"TARGET={target}",
           f"BUILD={build_dir.resolve()}"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0 or "warning" in (res.stdout + res.stderr).lower():
        raise RuntimeError(f"{' '.join(cmd)}:\n{res.stdout}{res.stderr}")
    return build_dir


def replay(target: str, build_dir: Path, vectors: Path, cost: Path | None = None,
           timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """Run the replay image on its board; stdout is what the host replay prints."""
    args = [str(vectors.resolve())] + ([str(cost.resolve())] if cost is not None else [])
    return subprocess.run(TARGETS[target].qemu(build_dir / "replay.elf", *args),
                          capture_output=True, text=True, check=False, timeout=timeout)


def parse_cost(text: str) -> dict[str, int]:
    return {k: int(v) for k, v in (kv.split("=") for kv in text.split())}


# --------------------------------------------------------------------------- stack


def _callgraph(ci_files: list[Path]) -> tuple[dict[str, int | None], dict[str, set[str]]]:
    """Frame bytes (None: external, unknown) and callees of every function of .ci files."""
    frames: dict[str, int | None] = {}
    calls: dict[str, set[str]] = {}
    node = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?(?:\\n(\d+) bytes \((\w+)\))?"')
    edge = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in ci_files:
        text = ci.read_text()
        for m in node.finditer(text):
            name, size, kind = m.groups()
            if size is not None:
                if kind != "static":
                    raise ValueError(f"{ci.name}: {name} has {kind} stack use ({size} B)")
                frames[name] = int(size)
            else:
                frames.setdefault(name, None)
        for m in edge.finditer(text):
            calls.setdefault(m.group(1), set()).add(m.group(2))
    return frames, calls


def leaf_frames(elf: Path, names: set[str]) -> dict[str, int]:
    """Stack bytes of library leaf routines, from the linked image's disassembly: the
    registers pushed plus any `sub sp`; a routine that calls on is refused."""
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)],
                         capture_output=True, text=True, check=True).stdout
    out: dict[str, int] = {}
    for block in re.split(r"\n(?=[0-9a-f]+ <)", dis):
        m = re.match(r"[0-9a-f]+ <([^>]+)>:", block)
        if m is None or m.group(1) not in names:
            continue
        size = 0
        for line in block.splitlines()[1:]:
            ins = line.split("\t")[1:]
            op = ins[0].strip() if ins else ""
            args = ins[1] if len(ins) > 1 else ""
            if op.startswith(("push", "stmdb")) and ("sp!" in args or op.startswith("push")):
                regs = re.search(r"\{([^}]*)\}", args)
                size += 4 * sum(_reg_count(r) for r in regs.group(1).split(",")) if regs else 0
            elif op.startswith("sub") and args.replace(" ", "").startswith("sp,"):
                imm = re.search(r"#(\d+)", args)
                size += int(imm.group(1)) if imm else 0
            elif op.startswith(("bl", "blx")) and not op.startswith("bls"):
                raise ValueError(f"{m.group(1)} calls on ({line.strip()}): not a leaf")
        out[m.group(1)] = size
    missing = names - out.keys()
    if missing:
        raise ValueError(f"library routines not found in {elf.name}: {sorted(missing)}")
    return out


def _reg_count(spec: str) -> int:
    spec = spec.strip()
    if "-" in spec:
        a, b = (int(r.strip()[1:]) for r in spec.split("-"))
        return b - a + 1
    return 1


def worst_stack(build_dir: Path, roots: tuple[str, ...] = ROOTS) -> tuple[int, list[str]]:
    """Deepest call chain from the roots: (bytes, chain). Recursion is refused."""
    frames, calls = _callgraph(sorted(build_dir.glob("*.ci")))
    external = {n for n, f in frames.items() if f is None}
    sizes = {n: f for n, f in frames.items() if f is not None}
    sizes.update(leaf_frames(build_dir / "replay.elf", external))

    def deepest(fn: str, seen: tuple[str, ...]) -> tuple[int, list[str]]:
        if fn in seen:
            raise ValueError(f"recursion: {' -> '.join((*seen, fn))}")
        best: tuple[int, list[str]] = (0, [])
        for callee in sorted(calls.get(fn, ())):
            got = deepest(callee, (*seen, fn))
            best = max(best, got, key=lambda t: t[0])
        return sizes[fn] + best[0], [fn, *best[1]]

    return max((deepest(r, ()) for r in roots), key=lambda t: t[0])


# --------------------------------------------------------------------------- footprint


def section_sizes(obj: Path) -> dict[str, int]:
    """Allocated section sizes of an object grouped as text (code + rodata), data, bss."""
    out = subprocess.run(["arm-none-eabi-size", "-A", str(obj)], capture_output=True,
                         text=True, check=True).stdout
    acc = {"text": 0, "data": 0, "bss": 0}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        name, size = parts[0], int(parts[1])
        if name.startswith((".text", ".rodata")):
            acc["text"] += size
        elif name.startswith(".data"):
            acc["data"] += size
        elif name.startswith(".bss") or name == "COMMON":
            acc["bss"] += size
    return acc


def undefined(obj: Path) -> set[str]:
    out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True,
                         text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def symbol_sizes(elf: Path, names: set[str]) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], capture_output=True,
                         text=True, check=True).stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] in names:
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


@dataclass(frozen=True)
class Footprint:
    target: str
    text: int  # shipped objects' .text + .rodata
    lib: int  # library routines they call, linked
    data: int
    bss: int
    structs: int  # params + state + input + output, held by the caller
    stack: int  # static worst case of the cyclic path
    chain: tuple[str, ...]

    @property
    def flash(self) -> int:
        return self.text + self.lib + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss + self.structs


def footprint(target: str, build_dir: Path, cost: dict[str, int]) -> Footprint:
    objs = [build_dir / o for o in SHIPPED]
    sizes = [section_sizes(o) for o in objs]
    calls = set().union(*(undefined(o) for o in objs))
    bad = calls - ALLOWED_CALLS
    if bad:
        raise ValueError(f"{target}: shipped code calls {sorted(bad)} (float or libc?)")
    lib = sum(symbol_sizes(build_dir / "replay.elf", calls).values())
    structs = sum(cost[f"sizeof_{n}"] for n in ("params", "state", "input", "output"))
    stack, chain = worst_stack(build_dir)
    return Footprint(target, sum(s["text"] for s in sizes), lib,
                     sum(s["data"] for s in sizes), sum(s["bss"] for s in sizes), structs,
                     stack, tuple(chain))


# --------------------------------------------------------------------------- table


def aggregate(costs: list[dict[str, int]]) -> dict[str, int]:
    """Cost figures of several replays on one target taken together."""
    return {"steps": sum(c["steps"] for c in costs),
            "insn_sum": sum(c["insn_sum"] for c in costs),
            "insn_min": min(c["insn_min"] for c in costs),
            "insn_max": max(c["insn_max"] for c in costs),
            "stack_max": max(c["stack_max"] for c in costs)}


def measure(build_root: Path, vectors: list[Path]) -> list[tuple[Footprint, dict[str, int]]]:
    """Build every target, replay every vector on it: (footprint, aggregated cost) rows."""
    rows = []
    for name in TARGETS:
        bdir = build(name, build_root / name)
        costs = []
        for vec in vectors:
            cfile = bdir / f"cost_{vec.stem}.txt"
            res = replay(name, bdir, vec, cfile)
            if res.returncode != 0:
                raise RuntimeError(f"{name} {vec.name}: rc {res.returncode} {res.stderr}")
            costs.append(parse_cost(cfile.read_text()))
        rows.append((footprint(name, bdir, costs[0]), aggregate(costs)))
    return rows


def table(rows: list[tuple[Footprint, dict[str, int]]]) -> str:
    head = ("| target (QEMU board) | flash B (code+tables / lib) | RAM B (static / structs) "
            "| stack B (static / measured) | instr./step mean / max | share of 1 ms "
            "(max) | clock |")
    lines = [head, "|" + "---|" * 7]
    for fp, t in rows:
        tg = TARGETS[fp.target]
        mean = t["insn_sum"] / t["steps"]
        share = 100.0 * t["insn_max"] / (tg.clock_hz * 1e-3)
        lines.append(
            f"| {fp.target} ({tg.machine}) | {fp.flash} ({fp.text} / {fp.lib}) | "
            f"{fp.ram} ({fp.data + fp.bss} / {fp.structs}) | {fp.stack} / {t['stack_max']} "
            f"| {mean:.0f} / {t['insn_max']} | {share:.2f} % | {tg.part} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", type=Path, default=None)
    ap.add_argument("--vectors", type=Path, default=FIRMWARE_DIR / "vectors")
    args = ap.parse_args(argv)
    ensure_tools()
    vectors = sorted(args.vectors.glob("*.csv"))
    tmp = None
    if args.build is None:
        tmp = tempfile.mkdtemp(prefix="fc_target_")
    root = args.build or Path(tmp)  # type: ignore[arg-type]
    try:
        rows = measure(root, vectors)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(table(rows))
    for fp, t in rows:
        print(f"{fp.target}: {t['steps']} steps, stack chain {' -> '.join(fp.chain)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
