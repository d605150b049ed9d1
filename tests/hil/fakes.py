"""Test doubles of the HIL fault tests: nodes impersonated from the test process.

`FakeDrive` impersonates the drive (FEEDBACK at a rate, from a per-tick script, on an
absolute schedule) and `FakeController` the controller (FORCE_CMD answering each FEEDBACK,
through a per-tick hook); both record everything they receive and send every frame through
an `Injector`, which keeps the list of what was sent.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import can

from controller.bench.fault_injector import Injector, feedback, force_command
from controller.bus.own import frames
from controller.bus.own.counters import TICK_MODULUS, unwrap_tick
from controller.bus.own.frames import Frame
from controller.runtime.timing import Schedule, now_ns, wait_until


@dataclass(frozen=True)
class Received:
    t_ns: int
    msg: can.Message

    def decoded(self) -> frames.AnyFrame | None:
        try:
            return frames.decode_can(self.msg)
        except frames.FrameError:
            return None


def _drain(bus: can.BusABC, into: list[Received], timeout: float) -> None:
    msg = bus.recv(timeout)
    while msg is not None:
        into.append(Received(now_ns(), msg))
        msg = bus.recv(0.0)


Step = tuple[Frame, str] | Callable[[], object]


class FakeDrive:
    """Impersonates the drive: at tick k sends the frames of ``script[k]`` (an item may
    also be a callable, run at that tick, e.g. a re-arm signal), on an absolute schedule
    at `rate_hz`, and records everything it receives (the controller's replies)."""

    def __init__(self, injector: Injector, rate_hz: float) -> None:
        self.inj, self.rate_hz = injector, rate_hz
        self.received: list[Received] = []

    def run(self, script: Sequence[Sequence[Step]], tail_s: float = 0.2) -> None:
        sched = Schedule.starting_now(self.rate_hz, 10_000_000)

        def poll(timeout: float) -> None:
            _drain(self.inj.bus, self.received, timeout)

        for k, items in enumerate(script):
            wait_until(sched.due(k), 0, poll)
            for item in items:
                if callable(item):
                    item()
                else:
                    self.inj.send(*item)
        end = now_ns() + round(tail_s * 1e9)
        wait_until(end, 0, poll)

    def wait_for_reply(self, kind: type, tick: int, timeout_s: float) -> None:
        """Receive (and record) until a reply of type `kind` for `tick` has come."""
        end = time.monotonic() + timeout_s
        seen = 0
        while time.monotonic() < end:
            _drain(self.inj.bus, self.received, 0.01)
            for r in self.received[seen:]:
                d = r.decoded()
                if isinstance(d, kind) and getattr(d, "tick", None) == tick:
                    return
            seen = len(self.received)
        raise AssertionError(f"no {kind.__name__} for tick {tick} in {timeout_s} s")

    def replies(self, kind: type) -> list[tuple[int, frames.AnyFrame]]:
        """Decoded received frames of one dataclass type, with arrival times."""
        out = []
        for r in self.received:
            d = r.decoded()
            if isinstance(d, kind):
                out.append((r.t_ns, d))
        return out


def steady_feedback(ticks: Iterable[int], x: float = 0.0, v: float = 0.0
                    ) -> list[list[Step]]:
    """A script of plain FEEDBACK frames for the given ticks."""
    return [[(feedback(x, v, k), "feedback")] for k in ticks]


Hook = Callable[[int, int, float], list[tuple[Frame, str]]]


class FakeController:
    """Impersonates the controller: answers each FEEDBACK(k) with the frames
    ``hook(k, alive, force)`` returns (default: one valid FORCE_CMD), recording all."""

    def __init__(self, injector: Injector, force: float = 0.25, hook: Hook | None = None
                 ) -> None:
        self.inj, self.force = injector, force
        self.hook = hook or (lambda k, alive, u: [(force_command(u, k, alive), "command")])
        self.received: list[Received] = []
        self.alive = 0
        self.tick: int | None = None

    def run(self, seconds: float, until_ticks: int | None = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.inj.bus.recv(0.05)
            if msg is None:
                continue
            self.received.append(Received(now_ns(), msg))
            if msg.arbitration_id != frames.FEEDBACK_ID:
                continue
            try:
                fb = frames.decode_can(msg)
            except frames.FrameError:
                continue
            assert isinstance(fb, frames.Feedback)
            k = fb.tick if self.tick is None else unwrap_tick(self.tick + TICK_MODULUS - 1,
                                                               fb.tick)
            self.tick = k
            items = self.hook(k, self.alive, self.force)
            for frame, kind in items:
                self.inj.send(frame, kind)
            self.alive += sum(1 for _f, kind in items if kind == "command")
            if until_ticks is not None and k >= until_ticks - 1:
                return
