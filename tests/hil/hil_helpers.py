"""Shared checks of the HIL tests (imported as a plain module: tests/hil is on sys.path)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections import Counter
from pathlib import Path

import can
import numpy as np

from controller.bench.closed_loop import Trace


def read_log(path: Path) -> list[can.Message]:
    """Every frame of a python-can log file (BLF here)."""
    with can.LogReader(path) as reader:
        return list(reader)


def missing_from_log(sent: list, logged: list[can.Message]) -> Counter:
    """Frames sent (objects with arbitration_id, data) that the log does not hold."""
    have = Counter((m.arbitration_id, bytes(m.data)) for m in logged)
    want = Counter((s.arbitration_id, bytes(s.data)) for s in sent)
    return want - have


def bitwise_equal(a: np.ndarray, b: np.ndarray) -> bool:
    """Same length and every float64 identical bit for bit (NaN patterns, -0.0 included)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool(np.all(a.view(np.int64) == b.view(np.int64)))


def differing_columns(hil: Trace, offline: Trace) -> dict[str, str]:
    """Columns of the offline trace that the HIL trace lacks or does not equal bitwise."""
    bad = {}
    for name in offline.names:
        if name not in hil.columns:
            bad[name] = "missing"
        elif not bitwise_equal(hil[name], offline[name]):
            d = np.flatnonzero(hil[name] != offline[name])
            first = int(d[0]) if d.size else -1
            bad[name] = (f"first difference at tick {first}: {hil[name][first]!r} != "
                         f"{offline[name][first]!r}" if d.size else "NaN pattern differs")
    return bad


def _open_files(entry: Path) -> str:
    """The targets of a process' open file descriptors, one per line."""
    names = []
    try:
        for fd in (entry / "fd").iterdir():
            with contextlib.suppress(OSError):
                names.append(os.readlink(fd))
    except OSError:
        pass
    return "\n".join(names)


def alive_pids_mentioning(text: str) -> list[int]:
    """PIDs of live processes whose command line or open files mention `text` (orphan
    check; a node forked from the harness' preloaded server has the server's command line,
    but its log and record files open)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next((line for line in (entry / "status").read_text().splitlines()
                          if line.startswith("State:")), "")
        except OSError:
            continue
        if "zombie" not in state and (text in cmd or text in _open_files(entry)):
            out.append(int(entry.name))
    return out


def scenario(*argv: str):  # -> Scenario
    """A Scenario from `friction-hil simulate`-style options (overrides recorded)."""
    import argparse

    from controller.cli.scenario_args import add_scenario_arguments, scenario_from_args

    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    return scenario_from_args(p.parse_args(list(argv)))


REPORT: list[str] = []  # timing lines printed at the end of the session (conftest)


class ControllerKiller:
    """Kills the run's controller (SIGKILL, by the pid its ready file names) once `log`
    holds `text` (after `delay` s), from a thread; `killed_at` holds the monotonic time of
    each kill."""

    def __init__(self, out: Path, log: str, text: str, delay: float = 0.0) -> None:
        self.killed_at: list[float] = []
        self._args = (out, out / log, text, delay)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        out, log, text, delay = self._args
        end = time.monotonic() + 300
        while time.monotonic() < end and text not in (log.read_text() if log.exists()
                                                      else ""):
            time.sleep(0.05)
        time.sleep(delay)
        ready = out / ".controller.ready"
        words = ready.read_text().split() if ready.exists() else []
        if words[:1] == ["ready"] and len(words) == 2:
            os.kill(int(words[1]), signal.SIGKILL)
            self.killed_at.append(time.monotonic())

    def join(self) -> list[float]:
        self._thread.join(10)
        return self.killed_at


def explain_misses(out: Path, ticks: list[int] | tuple[int, ...], rate_hz: float,
                   most: int = 5) -> str:
    """What the records say about the late ticks (for a failing timing test's message):
    per tick, in ms from its due instant t_k, when the drive woke, when the command of the
    tick came back (the drive's cmd_rx of the next row), the controller's receive and
    send, and the sentinels' gaps within [t_k - P, t_k + 2 P]."""
    from controller.bench.hil_results import read_record
    from controller.bench.stall_sentinel import read_gaps

    drive = read_record(out / "drive.csv")
    ctrl = read_record(out / "controller.csv")
    period = 1e9 / rate_hz
    gaps = {p.name: read_gaps(p) for p in sorted(out.glob("sentinel-cpu*.csv"))}
    due = (drive["wake_ns"] - drive["lateness_ns"]).astype(np.int64)
    row_of = {int(k): i for i, k in enumerate(ctrl["tick"])}
    lines = [f"period {period / 1e6:g} ms; times in ms from the tick's due instant"]
    for k in list(ticks)[:most]:
        t0 = int(due[k])

        def ms(ns: float, t0: int = t0) -> str:
            return f"{(ns - t0) / 1e6:+.1f}" if ns > 0 else "-"

        nxt = drive["cmd_rx_ns"][k + 1] if k + 1 < len(due) else -1
        i = row_of.get(k)
        c = f"controller rx {ms(ctrl['rx_ns'][i])} tx {ms(ctrl['tx_ns'][i])}" if i is not None \
            else "controller has no row"
        near = [f"{name[9:-4]} {ms(a)}..{ms(b)}" for name, g in gaps.items() for a, b in g
                if b > t0 - period and a < t0 + 2 * period]
        lines.append(f"tick {k}: drive woke {ms(drive['wake_ns'][k])}, cmd_rx {ms(nxt)}; {c}; "
                     f"gaps {near or 'none'}")
    return "\n".join(lines)
