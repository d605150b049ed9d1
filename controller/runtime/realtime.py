"""Real-time scheduling of a node process: SCHED_FIFO and locked memory where the user may,
and one line saying what was asked, what was got and why when they differ.

``--rt-priority auto`` (the default of every node and of ``friction-hil hil``) asks for
SCHED_FIFO `DEFAULT_PRIORITY` (below the stall sentinels' 99, so they can still tell a
platform stall from the loop's own lateness) and locked memory, ``mlockall(MCL_CURRENT |
MCL_FUTURE | MCL_ONFAULT)`` (`mlockall`), in a real-time run only: a lockstep run has no
deadline, so it stays at SCHED_OTHER (``auto`` there asks for nothing: FIFO nodes in
lockstep would only take the CPU from the rest of a machine, and locking costs memory;
an explicit priority is still honoured).
``--rt-priority 0`` is SCHED_OTHER and unlocked memory, explicitly; ``--rt-priority N``
asks for SCHED_FIFO N and locked memory.

What the process may (sched(7), mlock(2)):
- SCHED_FIFO N: with CAP_SYS_NICE (root has it unless a container took it away), or
  with N <= the soft RLIMIT_RTPRIO;
- mlockall: with CAP_IPC_LOCK, or with an unlimited RLIMIT_MEMLOCK. A finite limit is not
  used even when today's mappings fit it: under MCL_FUTURE every later allocation beyond
  it fails (a MemoryError in the middle of a run), which is worse than a page fault.

`plan` is the decision, a pure function of what was asked and `Privileges` (tested with
injected limits); `apply` carries it out, reads back what the kernel granted (`Realtime`,
which a node's summary records: `current`) and returns the line to log. Memory locks and
MCL_FUTURE are not inherited across fork(2), so a process forked from a preloaded server
(`controller.bench.launcher`) locks its own memory after the fork; the server itself
never locks. Standard library only.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import errno
import os
import resource
from dataclasses import dataclass

DEFAULT_PRIORITY = 10  # auto: SCHED_FIFO 10, below the stall sentinels' 99
MAX_PRIORITY = 99  # sched_get_priority_max(SCHED_FIFO) on Linux
CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
AUTO = "auto"


def parse_priority(text: str) -> int | None:
    """``auto`` -> None, ``0``..``99`` -> that int; ValueError (one line) otherwise."""
    if text.strip().lower() == AUTO:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"--rt-priority must be auto or 0..{MAX_PRIORITY}, got {text!r}") \
            from None
    if not 0 <= value <= MAX_PRIORITY:
        raise ValueError(f"--rt-priority must be auto or 0..{MAX_PRIORITY}, got {value}")
    return value


@dataclass(frozen=True)
class Privileges:
    """What bounds this process' scheduling and memory locking (limits: soft, -1 for
    unlimited)."""

    euid: int
    cap_sys_nice: bool
    cap_ipc_lock: bool
    rtprio_limit: int
    memlock_limit: int

    @classmethod
    def of_process(cls) -> Privileges:
        caps = _effective_caps()
        rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
        memlock = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
        inf = resource.RLIM_INFINITY
        return cls(os.geteuid(), bool(caps >> CAP_SYS_NICE & 1), bool(caps >> CAP_IPC_LOCK & 1),
                   -1 if rtprio == inf else int(rtprio), -1 if memlock == inf else int(memlock))

    def who(self) -> str:
        return "root" if self.euid == 0 else "not root"


def _effective_caps() -> int:
    """The effective capability set (CapEff of /proc/self/status; 0 if unreadable)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("CapEff:"):
                    return int(line.split()[1], 16)
    except (OSError, ValueError):
        pass
    return 0


@dataclass(frozen=True)
class Plan:
    """What to set: SCHED_FIFO `priority` (0: SCHED_OTHER), lock memory or not; `asked`
    in words, and why each part asked for is not done ("" when it is)."""

    priority: int
    lock_memory: bool
    asked: str
    why_not_fifo: str = ""
    why_not_locked: str = ""


def _size(n: int) -> str:
    return f"{n // 1024} KiB" if n < 1 << 20 else f"{n / (1 << 20):g} MiB"


def plan(asked: int | None, lockstep: bool, p: Privileges) -> Plan:
    """The decision (see the module docstring). `asked`: None for auto."""
    if asked == 0 or (asked is None and lockstep):
        why = "--rt-priority 0" if asked == 0 else "auto in lockstep: no deadlines"
        return Plan(0, False, f"SCHED_OTHER ({why})")
    prio = DEFAULT_PRIORITY if asked is None else asked
    words = f"SCHED_FIFO {prio} and locked memory" + (" (auto)" if asked is None else "")
    fifo_ok = p.cap_sys_nice or (p.rtprio_limit < 0 or prio <= p.rtprio_limit)
    why_fifo = "" if fifo_ok else (
        f"{p.who()} without CAP_SYS_NICE and RLIMIT_RTPRIO {p.rtprio_limit}"
        if p.euid == 0 else f"not root and RLIMIT_RTPRIO {p.rtprio_limit}")
    lock_ok = p.cap_ipc_lock or p.memlock_limit < 0
    why_lock = "" if lock_ok else (
        f"{'root without CAP_IPC_LOCK' if p.euid == 0 else 'not root'} and RLIMIT_MEMLOCK "
        f"{_size(p.memlock_limit)} (mlockall(MCL_FUTURE) needs it unlimited: a later "
        "allocation beyond it would fail)")
    return Plan(prio if fifo_ok else 0, lock_ok, words, why_fifo, why_lock)


@dataclass(frozen=True)
class Realtime:
    """What the process got (read back from the kernel), and what was asked and why it
    differs; a node's summary records it (`current`)."""

    policy: str  # SCHED_FIFO, SCHED_OTHER, ...
    priority: int
    memory_locked: bool
    locked_kib: int  # resident locked memory when it was read (what locking holds)
    asked: str
    why: str = ""  # "" when got what was asked

    @property
    def fifo(self) -> bool:
        return self.policy == "SCHED_FIFO"

    def got(self) -> str:
        """``SCHED_FIFO 10, memory locked (160 MiB)``; with what was asked and why, where
        it was not got."""
        prio = f" {self.priority}" if self.priority else ""
        mem = (f"locked ({self.locked_kib / 1024:.0f} MiB resident)" if self.memory_locked
               else "not locked")
        got = f"{self.policy}{prio}, memory {mem}"
        if self.why:
            return f"asked {self.asked}, got {got}: {self.why}"
        _, paren, reason = self.asked.partition(" (")  # SCHED_OTHER (why): say why
        return f"{got} ({reason}" if paren and not self.fifo else got

    def line(self, who: str) -> str:
        """The one line a node logs."""
        return f"{who}: real time: {self.got()}"


_POLICIES = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH",
                                         "SCHED_IDLE") if hasattr(os, n)}
_current: Realtime | None = None


def _locked_kib() -> int:
    """Resident locked memory (Locked of /proc/self/smaps_rollup; VmLck counts whole
    mappings, touched or not)."""
    try:
        with open("/proc/self/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Locked:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def memory_locked() -> bool:
    """Every mapping of this process locked (mlockall): VmLck, the locked mappings' size,
    is their whole size VmSize."""
    fields: dict[str, int] = {}
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key in ("VmLck", "VmSize"):
                    fields[key] = int(rest.split()[0])
    except (OSError, ValueError, IndexError):
        return False
    return fields.get("VmLck", 0) > 0 and fields["VmLck"] >= 0.9 * fields.get("VmSize", 0)


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def mlockall(flags: int = MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) -> str:
    """Lock every page of this process, now and later; "" or the error in words.

    With MCL_ONFAULT (Linux 4.4; without it where the kernel refuses the flag) a page is
    locked when first touched instead of every mapping being populated at once: in a
    node forked from the preloaded server, MCL_CURRENT alone faulted in and copied (COW)
    the server's whole address space, 155 MiB resident instead of 31 MiB here (OpenBLAS
    buffers, the stacks of threads the child does not have). What the node touches (its
    warm-up runs every cycle's code) stays resident."""
    try:
        if _libc().mlockall(ctypes.c_int(flags)) == 0:
            return ""
        err = ctypes.get_errno()
        if err == errno.EINVAL and flags & MCL_ONFAULT:  # a kernel before 4.4
            return mlockall(flags & ~MCL_ONFAULT)
        return f"mlockall: {os.strerror(err)} ({errno.errorcode.get(err, err)})"
    except (OSError, AttributeError) as exc:
        return f"mlockall: {exc}"


def read_back(asked: str, why: str) -> Realtime:
    """This process' scheduling and lock state as the kernel has it."""
    policy = os.sched_getscheduler(0)
    prio = os.sched_getparam(0).sched_priority
    return Realtime(_POLICIES.get(policy, str(policy)), prio, memory_locked(), _locked_kib(),
                    asked, why)


def apply(decision: Plan) -> Realtime:
    """Carry out `decision`; the state got (also what `current` returns from now on)."""
    global _current
    why = [w for w in (decision.why_not_fifo, decision.why_not_locked) if w]
    if decision.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(decision.priority))
        except OSError as exc:
            why.insert(0, f"sched_setscheduler: {exc.strerror or exc}")
    elif os.sched_getscheduler(0) != os.SCHED_OTHER and not decision.why_not_fifo:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # 0: explicitly
    if decision.lock_memory:
        failed = mlockall()
        if failed:
            why.append(failed)
    elif memory_locked() and not decision.why_not_locked:  # unlocked, explicitly
        _libc().munlockall()
    _current = read_back(decision.asked, "; ".join(why))
    return _current


def current() -> Realtime | None:
    """What `apply` got in this process, with the locked memory resident now (None if it
    never ran: not a node)."""
    if _current is None:
        return None
    return dataclasses.replace(_current, locked_kib=_locked_kib())
