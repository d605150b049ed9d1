"""Memory of both nodes over a long run (issue 15 item 4): the RSS curve of the emulated
CiA 402 drive and of ``python -m controller run --drive cia402`` in real time.

    python benchmarks/bench_memory.py [--minutes 10] [--rate 1000] [--lockstep]
        [--transport auto]

Both nodes run as processes on the HIL bus (`controller.bench.hil.Session`, which also
logs every frame), each streaming its record to disk. Every `--every` s the script reads
VmRSS of each process from /proc and prints it; at the end, each node's growth after the
first minute (or the first sixth of a shorter run) against the issue's budget of 10 MB.
The default is a short run (1 min at 1 kHz); the issue's figure is ``--minutes 10``.
``--lockstep`` runs both nodes in lockstep instead (as fast as the machine goes, the
ticks independent of its load): the growth per tick without real-time faults on a
loaded machine; the tick count of each sample is the controller record's row count.
Before the fix every record row was also kept in memory: about 630 (drive) and 820
(controller) bytes a tick, 0.5 GB an hour per node at 1 kHz. Measured here (2 cores,
load 5-8 from other jobs, so in lockstep): before, drive 39.4 -> 75.9 MB and controller
56.2 -> 108.3 MB from tick 7.7k to 72k (about 590 and 850 B a tick); after, drive 35.7
-> 35.7 MB and controller 51.0 -> 51.1 MB from tick 7k to 25.8k.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from controller.bench.hil import Session

NODE = 5
BUDGET_MB = 10.0


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _rows(path: Path) -> int:
    """Rows of a growing record so far (its lines, less the header)."""
    try:
        with open(path, "rb") as fh:
            return max(0, sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20),
                                                                     b"")) - 1)
    except OSError:
        return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--every", type=float, default=10.0, help="seconds between samples")
    ap.add_argument("--lockstep", action="store_true",
                    help="both nodes in lockstep (growth per tick on a loaded machine)")
    ap.add_argument("--transport", default="auto",
                    choices=("auto", "socketcan", "udp-loopback"))
    args = ap.parse_args()
    seconds = 60 * args.minutes
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        with Session(out, args.transport) as sess:
            drive = sess.spawn("drive", ["-m", "plant_emulator", "--drive", "cia402",
                                         "--node-id", str(NODE), "--idle-exit", "5",
                                         "--exit-on-session-end", "--mode",
                                         "lockstep" if args.lockstep else "realtime",
                                         "--log", str(out / "drive.csv"),
                                         "--summary", str(out / "drive.json")])
            ctrl = sess.spawn("controller", [
                "-m", "controller", "run", "--drive", "cia402", "--node-id", str(NODE),
                "--task", "sine", "--controller", "adaptive", "--rate", f"{args.rate:g}",
                "--duration", f"{seconds + 5:g}", "--stale-cycles", "50",
                *(["--lockstep"] if args.lockstep else []),
                "--log", str(out / "controller.csv"),
                "--summary", str(out / "controller.json")])
            how = "in lockstep" if args.lockstep else "in real time"
            print(f"RSS [MB] of both nodes, CiA 402 {how} at {args.rate:g} Hz for "
                  f"{args.minutes:g} min (samples every {args.every:g} s)")
            print(f"  {'t [s]':>7}{'ticks':>9}{'drive':>9}{'controller':>12}")
            curve: list[tuple[float, float, float]] = []
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < seconds:
                ended = [c for c in (drive, ctrl) if c.proc.poll() is not None]
                if ended:
                    for c in ended:
                        tail = c.log.read_text(errors="replace").splitlines()[-5:]
                        print(f"  {c.name} ended early (exit {c.proc.returncode}):",
                              *tail, sep="\n    ")
                    break
                curve.append((t, rss_mb(drive.proc.pid), rss_mb(ctrl.proc.pid)))
                ticks = _rows(out / "controller.csv.part")
                print(f"  {t:>7.0f}{ticks:>9}{curve[-1][1]:>9.1f}{curve[-1][2]:>12.1f}",
                      flush=True)
                time.sleep(args.every)
    if len(curve) < 3:
        return 1
    warm = min(60.0, seconds / 6)
    base = next(c for c in curve if c[0] >= warm)
    for i, name in ((1, "drive"), (2, "controller")):
        grown = max(c[i] for c in curve if c[0] >= warm) - base[i]
        print(f"  {name}: {grown:+.1f} MB after t = {base[0]:.0f} s (budget "
              f"{BUDGET_MB:g} MB: {'within' if grown <= BUDGET_MB else 'OVER'})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
