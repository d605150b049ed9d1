"""Memory of both nodes over a long run: the RSS curve of the drive
emulator and of ``python -m controller run``, for each drive profile (this project's
frames, ``friction-hil``, and CiA 402 cyclic synchronous torque, ``cia402``).

    python benchmarks/bench_memory.py [--minutes 10] [--rate 1000] [--every 30]
        [--drive both|friction-hil|cia402] [--lockstep] [--transport auto]

Both nodes run as processes on the HIL bus (`controller.bench.processes.Session`, which also
logs every frame), with the harness' own node options (`drive_args`, `controller_args`),
each streaming its record to disk. Every `--every` s the script reads VmRSS of each
process from /proc and prints it; at the end, per profile and node, the largest RSS after
the first minute (or the first sixth of a shorter run) less the RSS at that instant,
against a budget of 10 MB (no leak over a long run). Exit 1 if a node is over the budget
or ended before the run did (no verdict then). The profiles run one after the other. The
default is a short run (1 min at 1 kHz); the budget's figure is ``--minutes 10``.
``--lockstep`` runs both nodes in lockstep instead (as fast as the machine goes, the
ticks independent of its load); the tick count of each sample is the controller record's
row count.

Before the fix every record row was also kept in memory: about 630 (drive) and 820
(controller) bytes a tick, 0.5 GB an hour per node at 1 kHz. Measured here (2 cores,
load 5-8 from other jobs, so in lockstep): before, drive 39.4 -> 75.9 MB and controller
56.2 -> 108.3 MB from tick 7.7k to 72k (about 590 and 850 B a tick); after, drive 35.7
-> 35.7 MB and controller 51.0 -> 51.1 MB from tick 7k to 25.8k.

``--minutes 10`` at 1 kHz here (2 cores, other agents' jobs on the machine, load 1-6),
RSS [MB] every 60 s (t = 0, 60, ..., 600 s):

  friction-hil, real time: drive 37.9 40.5 40.5 40.5 40.5 40.5 40.5 40.5 40.5 40.5
      40.5; controller 51.3 51.6 51.6 51.6 51.6 51.6 51.6 51.6 51.6 51.6 51.6:
      +0.0 / +0.0 MB after minute 1, within the budget. 594 010 controller cycles; a
      host stall of 50 cycles at 6 s latched the controller's fault and the drive's safe
      torque off, after which both ran on at zero force, recording every cycle.
  cia402, real time: no 10-minute verdict. Its session ends at the first fault, and a
      host stall of 50 ms or more is one: at 24 s (normal scheduling: SYNC lost), at 5 s
      (SCHED_FIFO 10: FEEDBACK_STALE), at 432 s (SCHED_FIFO 10: SYNC lost). The last
      one up to then, every 60 s: drive 39.4 40.5 40.5 40.5 40.5 40.5 40.5 40.5,
      controller 49.4 49.7 49.7 49.7 49.7 49.7 49.7 49.7 (432 226 cycles; +0.0 / +0.0
      MB from minute 1 to minute 7).
  cia402, ``--lockstep`` (10 min of wall time, 948 535 cycles, 1.6 times a 10-minute
      run at 1 kHz): drive 39.5 41.0 41.1 41.0 41.1 41.1 41.1 41.1 41.1 40.6 41.2;
      controller 48.6 49.1 49.1 50.1 50.3 50.2 50.3 50.3 50.3 49.1 50.4: +0.2 / +1.3 MB,
      within (the controller moves between 49.1 and 50.4 MB from one sample to the next:
      the record's rows formatted between two writes, ~1600 a second in lockstep).

Two runs before this one found bugs of the own-frames profile under that load, since
fixed: the controller took its drive catching up after a late FEEDBACK for a second
sender and stayed stuck (its RSS flat, its record stopped); the drive's late commands
waited in a list scanned twice a tick (drive 40.2 -> 46.0 MB in 4 minutes, 4 ms a tick,
134 s behind its schedule).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from controller.bench.processes import Session
from controller.bench.profiles import HilConfig, controller_args, drive_args
from controller.bench.scenario import Scenario
from controller.runtime.records import read_json

BUDGET_MB = 10.0
PROFILES = ("friction-hil", "cia402")


def rss_mb(pid: int) -> float:
    """VmRSS of a process [MB]; NaN once it has ended."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return float("nan")
    for line in text.splitlines():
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


@dataclass(frozen=True)
class Verdict:
    """One node's growth: RSS at `t_base` s and the largest RSS after it [MB]."""

    profile: str
    node: str
    t_base: float
    base_mb: float
    max_mb: float

    @property
    def grown_mb(self) -> float:
        return self.max_mb - self.base_mb

    @property
    def ok(self) -> bool:
        return self.grown_mb <= BUDGET_MB


def verdicts(profile: str, curve: list[tuple[float, float, float]], warm: float
             ) -> list[Verdict]:
    """Per node (drive, controller) of a curve of (t, drive MB, controller MB) samples."""
    after = [c for c in curve if c[0] >= warm and not any(map(math.isnan, c))]
    base = after[0]
    return [Verdict(profile, name, base[0], base[i], max(c[i] for c in after))
            for i, name in ((1, "drive"), (2, "controller"))]


def run_profile(profile: str, args: argparse.Namespace, out: Path
                ) -> tuple[list[Verdict], str | None]:
    """Both nodes of one profile for the run's length: the verdicts, or why none."""
    seconds = 60 * args.minutes
    mode = "lockstep" if args.lockstep else "realtime"
    # Enough ticks for the whole run: in lockstep the nodes go faster than real time.
    ticks_s = (seconds + 60) * (20 if args.lockstep else 1)
    cfg = HilConfig(Scenario("sine", "adaptive", ticks_s, args.rate), mode,
                    args.transport, stale_cycles=50, cmd_timeout_cycles=50, drive=profile,
                    plot=False)
    with Session(out, args.transport) as sess:
        budget = sess.startup_budget()
        rt = ["--rt-priority", str(args.rt_priority)] if args.rt_priority else []
        d_cmd = [*drive_args(cfg, out / "drive.options.json", budget), *rt, "--log",
                 str(out / "drive.csv"), "--summary", str(out / "drive.json")]
        c_cmd = [*controller_args(cfg, out / "controller.options.json", budget), *rt,
                 "--log", str(out / "controller.csv"), "--summary",
                 str(out / "controller.json")]
        if profile == "cia402":  # the slave is up before the master resets it
            drive = sess.spawn("drive", d_cmd)
            ctrl = sess.spawn("controller", c_cmd)
        else:  # the drive starts its clock at once: the controller listens first
            ctrl = sess.spawn("controller", c_cmd)
            drive = sess.spawn("drive", d_cmd)
        how = "in lockstep" if args.lockstep else "in real time" + (
            f" (SCHED_FIFO {args.rt_priority})" if args.rt_priority else "")
        print(f"\n=== {profile}: RSS [MB] of both nodes {how} at {args.rate:g} Hz for "
              f"{args.minutes:g} min (samples every {args.every:g} s, pids "
              f"{drive.proc.pid} / {ctrl.proc.pid})")
        print(f"  {'t [s]':>7}{'ticks':>9}{'drive':>9}{'controller':>12}")
        curve: list[tuple[float, float, float]] = []
        why = None
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < seconds:
            ended = [c for c in (drive, ctrl) if c.proc.poll() is not None]
            if ended:
                for c in ended:
                    tail = c.log.read_text(errors="replace").splitlines()[-5:]
                    print(f"  {c.name} ended early (exit {c.proc.returncode}):",
                          *tail, sep="\n    ")
                why = f"{', '.join(c.name for c in ended)} ended at t = {t:.0f} s"
                break
            curve.append((t, rss_mb(drive.proc.pid), rss_mb(ctrl.proc.pid)))
            ticks = _rows(out / "controller.csv.part")
            print(f"  {t:>7.0f}{ticks:>9}{curve[-1][1]:>9.1f}{curve[-1][2]:>12.1f}",
                  flush=True)
            time.sleep(max(0.0, t0 + len(curve) * args.every - time.monotonic()))
        last = (time.monotonic() - t0, rss_mb(drive.proc.pid), rss_mb(ctrl.proc.pid))
        if why is None and not any(math.isnan(v) for v in last):  # at the end of the run
            curve.append(last)
            print(f"  {last[0]:>7.0f}{_rows(out / 'controller.csv.part'):>9}"
                  f"{last[1]:>9.1f}{last[2]:>12.1f}")
        # The controller first, with time to end its session (CiA 402: the master's
        # shutdown waits for the drive's answers), then the drive.
        ctrl.stop(grace=90.0)
        drive.stop(grace=30.0)
    # How the run went (not part of the verdict; the session stops both nodes at the
    # end, and a node may note the other's going then).
    for node in ("drive", "controller"):
        try:
            s = read_json(out / f"{node}.json")
        except (OSError, ValueError):
            continue
        events = [(e["fault"], e["tick"]) for e in s.get("fault_events") or []]
        if s.get("sto"):
            events.append((s["sto"].get("reason"), s["sto"].get("tick")))
        print(f"  {node}: {s.get('cycles', s.get('ticks', '?'))} cycles, "
              f"faults {events or 'none'}")
    if why is not None:
        return [], why
    warm = min(60.0, seconds / 6)
    if sum(c[0] >= warm for c in curve) < 2:
        return [], f"fewer than 2 samples after t = {warm:g} s"
    return verdicts(profile, curve, warm), None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--every", type=float, default=10.0, help="seconds between samples")
    ap.add_argument("--drive", default="both", choices=("both", *PROFILES),
                    help="the drive profile(s) to run (both: one after the other)")
    ap.add_argument("--lockstep", action="store_true",
                    help="both nodes in lockstep (growth per tick on a loaded machine)")
    ap.add_argument("--transport", default="auto",
                    choices=("auto", "socketcan", "udp-loopback"))
    ap.add_argument("--rt-priority", type=int, default=0, metavar="P",
                    help="SCHED_FIFO priority of both nodes (root; 0: normal scheduling): "
                         "a CiA 402 session ends at its first fault, e.g. a SYNC stall")
    args = ap.parse_args()
    if not (args.minutes > 0 and args.every > 0):
        ap.error("--minutes and --every must be > 0")
    profiles = PROFILES if args.drive == "both" else (args.drive,)
    print(f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f} at the start")
    results: list[Verdict] = []
    failed: list[str] = []
    for profile in profiles:
        with tempfile.TemporaryDirectory() as tmp:
            got, why = run_profile(profile, args, Path(tmp))
        results += got
        if why is not None:
            failed.append(f"{profile}: {why}")
    print(f"\nverdict (largest RSS after t0 less RSS at t0, budget {BUDGET_MB:g} MB):")
    for v in results:
        print(f"  {v.profile:<13}{v.node:<11} t0 = {v.t_base:4.0f} s: {v.base_mb:6.1f} -> "
              f"max {v.max_mb:6.1f} MB = {v.grown_mb:+5.1f} MB  "
              f"{'within' if v.ok else 'OVER'}")
    for f in failed:
        print(f"  {f}: no verdict")
    print(f"load {os.getloadavg()[0]:.1f} at the end")
    return 0 if results and not failed and all(v.ok for v in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
