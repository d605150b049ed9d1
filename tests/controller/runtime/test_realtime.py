"""SCHED_FIFO and locked memory by default where the user may (`controller.runtime.realtime`):
the decision with injected privileges, and what real processes get (this one's forked
children: as root, and after dropping to an unprivileged user with lowered limits)."""

from __future__ import annotations

import json
import os
import resource

import pytest

from controller.runtime import realtime
from controller.runtime.process import tune_process
from controller.runtime.realtime import DEFAULT_PRIORITY, Plan, Privileges, parse_priority, plan

ROOT = Privileges(0, cap_sys_nice=True, cap_ipc_lock=True, rtprio_limit=0, memlock_limit=8 << 20)
USER = Privileges(1000, cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=0,
                  memlock_limit=8 << 20)
NOBODY = 65534


def test_auto_is_fifo_10_and_locked_memory_for_root() -> None:
    p = plan(None, False, ROOT)
    assert (p.priority, p.lock_memory, p.why_not_fifo, p.why_not_locked) == (
        DEFAULT_PRIORITY, True, "", "")
    assert DEFAULT_PRIORITY < 99  # below the stall sentinels


def test_auto_for_a_user_without_limits_says_why_and_stays_normal() -> None:
    p = plan(None, False, USER)
    assert p.priority == 0 and not p.lock_memory
    assert p.why_not_fifo == "not root and RLIMIT_RTPRIO 0"
    assert p.why_not_locked.startswith("not root and RLIMIT_MEMLOCK 8 MiB")


def test_the_limits_a_user_was_given_are_used() -> None:
    allowed = Privileges(1000, False, False, rtprio_limit=20, memlock_limit=-1)
    assert plan(None, False, allowed) == Plan(DEFAULT_PRIORITY, True,
                                              "SCHED_FIFO 10 and locked memory (auto)")
    p = plan(30, False, allowed)  # above the user's RLIMIT_RTPRIO
    assert p.priority == 0 and p.why_not_fifo == "not root and RLIMIT_RTPRIO 20"
    assert p.lock_memory  # memory still locked: the run goes on at SCHED_OTHER
    only_unlimited = Privileges(1000, False, False, rtprio_limit=-1, memlock_limit=1 << 40)
    assert plan(None, False, only_unlimited).priority == DEFAULT_PRIORITY
    assert not plan(None, False, only_unlimited).lock_memory  # finite: MCL_FUTURE could fail


def test_root_without_the_capabilities_says_so() -> None:
    boxed = Privileges(0, cap_sys_nice=False, cap_ipc_lock=False, rtprio_limit=0,
                       memlock_limit=64 << 10)
    p = plan(None, False, boxed)
    assert p.why_not_fifo == "root without CAP_SYS_NICE and RLIMIT_RTPRIO 0"
    assert p.why_not_locked.startswith("root without CAP_IPC_LOCK and RLIMIT_MEMLOCK 64 KiB")


def test_lockstep_auto_and_zero_are_normal_scheduling_and_an_explicit_priority_is_honoured(
) -> None:
    assert plan(None, True, ROOT) == Plan(0, False,
                                          "SCHED_OTHER (auto in lockstep: no deadlines)")
    assert plan(0, False, ROOT) == Plan(0, False, "SCHED_OTHER (--rt-priority 0)")
    assert plan(50, True, ROOT).priority == 50 and plan(50, True, ROOT).lock_memory


@pytest.mark.parametrize(("text", "value"), [("auto", None), ("AUTO", None), ("0", 0),
                                             ("99", 99), ("10", 10)])
def test_parse_priority(text: str, value: int | None) -> None:
    assert parse_priority(text) == value


@pytest.mark.parametrize("text", ["-1", "100", "ten", ""])
def test_parse_priority_refuses(text: str) -> None:
    with pytest.raises(ValueError, match=r"--rt-priority must be auto or 0\.\.99"):
        parse_priority(text)


def _in_child(body) -> dict:  # type: ignore[no-untyped-def]
    """Run `body()` in a forked child (this interpreter, its imports done), its JSON back."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        os.close(r)
        try:
            out = json.dumps(body())
        except BaseException as exc:  # reported to the parent
            out = json.dumps({"error": repr(exc)})
        os.write(w, out.encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as fh:
        text = fh.read()
    os.waitpid(pid, 0)
    data = json.loads(text)
    assert "error" not in data, data["error"]
    return data


def _state(got: realtime.Realtime) -> dict:
    return {"policy": got.policy, "priority": got.priority, "locked": got.memory_locked,
            "kib": got.locked_kib, "why": got.why, "line": got.line("node"),
            "sched": os.sched_getscheduler(0) == os.SCHED_FIFO}


@pytest.mark.skipif(os.geteuid() != 0, reason="root's path: the test below is the user's")
def test_root_gets_fifo_and_locked_memory_after_a_fork() -> None:
    """A node forked from a preloaded server locks after the fork (locks are not
    inherited) and only what it touches is resident (MCL_ONFAULT)."""
    s = _in_child(lambda: _state(tune_process(None, None, False, "node")))
    assert (s["policy"], s["priority"], s["locked"], s["why"], s["sched"]) == (
        "SCHED_FIFO", DEFAULT_PRIORITY, True, "", True)
    assert 0 < s["kib"] < 512 * 1024  # the touched pages, not every mapping populated
    assert s["line"].startswith("node: real time: SCHED_FIFO 10, memory locked (")
    assert not realtime.memory_locked()  # the parent (a fork server) locked nothing


def test_an_unprivileged_user_with_lowered_limits_runs_normal_and_says_why() -> None:
    """The real refusal: a child drops to an unprivileged user (as root: setuid clears the
    capabilities) with RLIMIT_RTPRIO 0 and RLIMIT_MEMLOCK 64 KiB; auto says why and stays
    at SCHED_OTHER; forcing the calls anyway, the kernel refuses both and that is said."""
    def body() -> dict:
        if os.geteuid() == 0:
            resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
            resource.setrlimit(resource.RLIMIT_MEMLOCK, (64 << 10, 64 << 10))
            os.setgid(NOBODY)
            os.setuid(NOBODY)
        priv = Privileges.of_process()
        auto = _state(realtime.apply(plan(None, False, priv)))
        forced = _state(realtime.apply(Plan(DEFAULT_PRIORITY, True, "forced")))
        return {"auto": auto, "forced": forced, "rtprio": priv.rtprio_limit,
                "nice": priv.cap_sys_nice}

    s = _in_child(body)
    if s["nice"] or s["rtprio"] != 0:
        pytest.fail(f"this user may set SCHED_FIFO (CAP_SYS_NICE or RLIMIT_RTPRIO "
                    f"{s['rtprio']}): the refusal is not tested here")
    auto, forced = s["auto"], s["forced"]
    assert (auto["policy"], auto["locked"], auto["sched"]) == ("SCHED_OTHER", False, False)
    assert "not root and RLIMIT_RTPRIO 0" in auto["why"]
    assert "RLIMIT_MEMLOCK 64 KiB" in auto["why"]
    assert auto["line"].startswith("node: real time: asked SCHED_FIFO 10 and locked memory "
                                   "(auto), got SCHED_OTHER, memory not locked: not root")
    assert forced["policy"] == "SCHED_OTHER" and not forced["locked"]
    assert "sched_setscheduler: Operation not permitted" in forced["why"]
    assert "mlockall:" in forced["why"]
