"""Build firmware_ref for the Cortex-M targets, replay golden vectors in qemu-system-arm,
and measure footprint and cost per step (the table of firmware_ref/README.md).

    python firmware_ref/target/measure.py [--build DIR] [--vectors DIR] [--readme]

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

#: Regression budgets (bytes): the worst-case stack of the step and of the cyclic entry,
#: and the linked .text (+.rodata: the tables) of the shipped objects. About 25 % above
#: what they are; growing past them is a decision to record here, not drift.
BUDGETS: dict[str, dict[str, int]] = {
    "cortex-m4": {"stack_step": 330, "stack_cycle": 500, "text": 20_000},
    "cortex-m3": {"stack_step": 330, "stack_cycle": 500, "text": 20_000},
    "cortex-m0plus": {"stack_step": 560, "stack_cycle": 740, "text": 22_000},
}
#: objects that would ship in the drive's firmware
SHIPPED = ("fc.o", "fc_cycle.o", "fc_can.o")
#: the entries whose deepest call chains are the worst-case stacks
ROOTS = ("fc_step", "fc_cycle")
#: fc_cycle's one indirect call is the reference callback; in the replay it is this one
INDIRECT = "lookup_ref"
#: library routines the shipped code may call (integer helpers and struct copies)
ALLOWED_CALLS = {"__aeabi_lmul", "__aeabi_llsl", "__aeabi_llsr", "__aeabi_lasr",
                 "__aeabi_uidivmod", "__aeabi_uidiv", "memcpy", "memset", "__aeabi_memcpy",
                 "__aeabi_memset"}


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
           timeout: float = 300.0, frames: bool = False) -> subprocess.CompletedProcess[str]:
    """Run the replay image on its board; stdout is what the host replay prints (step
    vectors, or with `frames` the frame vectors through fc_cycle)."""
    args = (["--frames"] if frames else []) + [str(vectors.resolve())] + (
        [str(cost.resolve())] if cost is not None else [])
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
    """Stack bytes of library routines, from the linked image's disassembly: registers
    pushed plus any `sub sp`, plus the deepest routine each calls (`bl`), recursively."""
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)],
                         capture_output=True, text=True, check=True).stdout
    own: dict[str, int] = {}
    callees: dict[str, set[str]] = {}
    for block in re.split(r"\n(?=[0-9a-f]+ <)", dis):
        m = re.match(r"[0-9a-f]+ <([^>]+)>:", block)
        if m is None:
            continue
        name, size, calls = m.group(1), 0, set()
        for line in block.splitlines()[1:]:
            ins = line.split("\t")[1:]
            op = ins[0].strip() if ins else ""
            args = ins[1] if len(ins) > 1 else ""
            if op.startswith("push") or (op.startswith("stmdb") and "sp!" in args):
                regs = re.search(r"\{([^}]*)\}", args)
                size += 4 * sum(_reg_count(r) for r in regs.group(1).split(",")) if regs else 0
            elif op.startswith("sub") and args.replace(" ", "").startswith("sp,"):
                imm = re.search(r"#(\d+)", args)
                size += int(imm.group(1)) if imm else 0
            elif re.fullmatch(r"blx?(\.w)?", op):
                target = re.search(r"<([^>+]+)", line)
                calls.add(target.group(1) if target else "<register>")
        own[name], callees[name] = size, calls

    def frame(name: str, seen: tuple[str, ...]) -> int:
        if name in seen:
            raise ValueError(f"recursion in library code: {' -> '.join((*seen, name))}")
        if name not in own:
            raise ValueError(f"library routine {name} not found in {elf.name}")
        if "<register>" in callees[name]:
            raise ValueError(f"{name} calls through a register: no static bound")
        return own[name] + max((frame(c, (*seen, name)) for c in callees[name] if c != name),
                               default=0)

    return {n: frame(n, ()) for n in names}


def _reg_count(spec: str) -> int:
    spec = spec.strip()
    if "-" in spec:
        a, b = (int(r.strip()[1:]) for r in spec.split("-"))
        return b - a + 1
    return 1


def worst_stack(build_dir: Path, root: str = "fc_step") -> tuple[int, list[str]]:
    """Deepest call chain from `root`: (bytes, chain). The indirect call (fc_cycle's
    reference callback) is the replay's `INDIRECT`; recursion is refused."""
    frames, calls = _callgraph(sorted(build_dir.glob("*.ci")))
    indirect = [n for n in frames if n.rsplit(":", 1)[-1] == INDIRECT and frames[n]]
    reach, todo = set(), [root]
    while todo:  # what the root can reach (the callback stands for the indirect call)
        fn = todo.pop()
        if fn not in reach:
            reach.add(fn)
            todo += [indirect[0] if c == "__indirect_call" and len(indirect) == 1 else c
                     for c in calls.get(fn, ())]
    external = {n for n in reach if frames.get(n) is None and n != "__indirect_call"}
    sizes = {n: f for n, f in frames.items() if f is not None}
    sizes.update(leaf_frames(build_dir / "replay.elf", external))

    def deepest(fn: str, seen: tuple[str, ...]) -> tuple[int, list[str]]:
        if fn in seen:
            raise ValueError(f"recursion: {' -> '.join((*seen, fn))}")
        if fn == "__indirect_call":
            if len(indirect) != 1:
                raise ValueError(f"indirect call but no single {INDIRECT} frame")
            fn = indirect[0]
        best: tuple[int, list[str]] = (0, [])
        for callee in sorted(calls.get(fn, ())):
            got = deepest(callee, (*seen, fn))
            best = max(best, got, key=lambda t: t[0])
        return sizes[fn] + best[0], [fn.rsplit(":", 1)[-1], *best[1]]

    return deepest(root, ())


# --------------------------------------------------------------------------- footprint


def linked_sizes(build_dir: Path, objects: tuple[str, ...]) -> dict[str, int]:
    """Bytes the linked image holds from `objects` (after --gc-sections), from the map:
    text (code + rodata), data, bss."""
    text = (build_dir / "replay.map").read_text()
    text = text[text.index("Linker script and memory map"):]
    acc = {"text": 0, "data": 0, "bss": 0}
    kinds = {".text": "text", ".rodata": "text", ".data": "data", ".bss": "bss"}
    section = None  # a long section name stands alone on its line
    for line in text.splitlines():
        m = re.match(r"^ (\.[A-Za-z_]+)\S*(?:\s+0x[0-9a-f]+\s+0x([0-9a-f]+) (\S+))?$", line)
        if m is None:
            m2 = re.match(r"^\s+0x[0-9a-f]+\s+0x([0-9a-f]+) (\S+)$", line)
            if m2 is not None and section is not None:
                size, obj = int(m2.group(1), 16), Path(m2.group(2)).name
                if obj in objects and section in kinds:
                    acc[kinds[section]] += size
            section = None
            continue
        section = m.group(1)
        if m.group(2) is not None:
            if Path(m.group(3)).name in objects and section in kinds:
                acc[kinds[section]] += int(m.group(2), 16)
            section = None
    return acc


def undefined(obj: Path) -> set[str]:
    out = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True,
                         text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def defined(obj: Path) -> set[str]:
    out = subprocess.run(["arm-none-eabi-nm", "--defined-only", str(obj)],
                         capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def external_calls(build_dir: Path) -> set[str]:
    """What the shipped objects call outside themselves."""
    objs = [build_dir / o for o in SHIPPED]
    return set().union(*(undefined(o) for o in objs)) - set().union(*(defined(o)
                                                                          for o in objs))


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
    text: int  # shipped objects' .text + .rodata, linked
    lib: int  # library routines they call, linked
    data: int
    bss: int
    structs: int  # fc_params_t + fc_cycle_t (the step's state inside), held by the caller
    stack_step: int  # static worst case of fc_step
    stack_cycle: int  # static worst case of fc_cycle (reference callback included)
    chain_step: tuple[str, ...]
    chain_cycle: tuple[str, ...]

    @property
    def flash(self) -> int:
        return self.text + self.lib + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss + self.structs


def footprint(target: str, build_dir: Path, cost: dict[str, int]) -> Footprint:
    calls = external_calls(build_dir)
    bad = calls - ALLOWED_CALLS
    if bad:
        raise ValueError(f"{target}: shipped code calls {sorted(bad)} (float or libc?)")
    lib = sum(symbol_sizes(build_dir / "replay.elf", calls).values())
    sizes = linked_sizes(build_dir, SHIPPED)
    structs = cost["sizeof_params"] + cost["sizeof_cycle"]
    step, chain_step = worst_stack(build_dir, "fc_step")
    cyc, chain_cycle = worst_stack(build_dir, "fc_cycle")
    return Footprint(target, sizes["text"], lib, sizes["data"], sizes["bss"], structs,
                     step, cyc, tuple(chain_step), tuple(chain_cycle))


# --------------------------------------------------------------------------- table


def aggregate(costs: list[dict[str, int]]) -> dict[str, int]:
    """Cost figures of several replays on one target taken together."""
    return {"steps": sum(c["steps"] for c in costs),
            "insn_sum": sum(c["insn_sum"] for c in costs),
            "insn_min": min(c["insn_min"] for c in costs),
            "insn_max": max(c["insn_max"] for c in costs),
            "stack_max": max(c["stack_max"] for c in costs)}


def frame_vector_files() -> list[Path]:
    return sorted((FIRMWARE_DIR / "frame_vectors").glob("*.csv"))


def replay_all(name: str, bdir: Path, vectors: list[Path], frames: bool
               ) -> dict[str, int]:
    costs = []
    for vec in vectors:
        cfile = bdir / f"cost_{'f_' if frames else ''}{vec.stem}.txt"
        res = replay(name, bdir, vec, cfile, frames=frames)
        if res.returncode != 0:
            raise RuntimeError(f"{name} {vec.name}: rc {res.returncode} {res.stderr}")
        costs.append(parse_cost(cfile.read_text()))
    return combine(costs)


def combine(costs: list[dict[str, int]]) -> dict[str, int]:
    """`aggregate` plus the struct sizes the replays report."""
    return aggregate(costs) | {k: v for k, v in costs[0].items() if k.startswith("sizeof")}


README_START, README_END = "<!-- fc-target-table -->\n", "\n<!-- /fc-target-table -->"
Row = tuple[Footprint, dict[str, int], dict[str, int]]


def measure(build_root: Path, vectors: list[Path], frame_vectors: list[Path]) -> list[Row]:
    """Build every target, replay every vector on it: (footprint, step cost, cycle cost)."""
    rows = []
    for name in TARGETS:
        bdir = build(name, build_root / name)
        step = replay_all(name, bdir, vectors, frames=False)
        cyc = replay_all(name, bdir, frame_vectors, frames=True)
        rows.append((footprint(name, bdir, step), step, cyc))
    return rows


def table(rows: list[Row]) -> str:
    head = ("| target (QEMU board) | flash B (code+tables / lib) "
            "| RAM B (static / params + cycle) "
            "| fc_step stack B (static / measured) | fc_step instr. mean / max "
            "| fc_cycle stack B (static / measured) | fc_cycle instr. mean / max "
            "| fc_cycle max, share of 1 ms | at |")
    lines = [head, "|" + "---|" * 9]
    for fp, st, cy in rows:
        tg = TARGETS[fp.target]
        share = 100.0 * cy["insn_max"] / (tg.clock_hz * 1e-3)
        lines.append(
            f"| {fp.target} ({tg.machine}) | {fp.flash} ({fp.text} / {fp.lib}) | "
            f"{fp.ram} ({fp.data + fp.bss} / {fp.structs}) "
            f"| {fp.stack_step} / {st['stack_max']} "
            f"| {st['insn_sum'] / st['steps']:.0f} / {st['insn_max']} "
            f"| {fp.stack_cycle} / {cy['stack_max']} "
            f"| {cy['insn_sum'] / cy['steps']:.0f} / {cy['insn_max']} "
            f"| {share:.2f} % | {tg.part} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", type=Path, default=None)
    ap.add_argument("--vectors", type=Path, default=FIRMWARE_DIR / "vectors")
    ap.add_argument("--readme", action="store_true",
                    help="write the table into firmware_ref/README.md")
    args = ap.parse_args(argv)
    ensure_tools()
    vectors = sorted(args.vectors.glob("*.csv"))
    tmp = None
    if args.build is None:
        tmp = tempfile.mkdtemp(prefix="fc_target_")
    root = args.build or Path(tmp)  # type: ignore[arg-type]
    try:
        rows = measure(root, vectors, frame_vector_files())
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(table(rows))
    if args.readme:
        readme = FIRMWARE_DIR / "README.md"
        text = readme.read_text()
        a = text.index(README_START) + len(README_START)
        readme.write_text(text[:a] + table(rows) + text[text.index(README_END):])
    for fp, st, cy in rows:
        print(f"{fp.target}: {st['steps']} steps, {cy['steps']} periods; deepest chains "
              f"{' -> '.join(fp.chain_step)}; {' -> '.join(fp.chain_cycle)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
