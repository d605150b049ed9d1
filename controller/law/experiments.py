"""Identification experiments as one fixed-step Controller: what commissioning
an axis runs through the drive seam, exactly like a control law.

The plan (`plan_experiments`) is a list of segments with fixed tick ranges, each ending at
zero force, planned inside the axis' safety window (`Window`):

- ``ramp``: a slow force ramp from zero in one direction until |v| > v_detect (breakaway:
  static friction, eq. 2.4's alpha0 + alpha1), then zero force;
- ``pulse``: a force step above breakaway to a speed, then braking: a rough mass from the
  accelerations at two force levels, for the velocity loop's gain;
- ``stribeck``: a velocity PI loop holding one constant speed (the steady force there is
  F_ss(v) = b v + g(v), eq. 2.8); log-spaced speeds, both directions;
- ``mass``: the velocity loop on v_m (1 + 0.5 sin(2 pi f t)) at speed, where friction is
  the curve's: m dv/dt = u - F_ss(v);
- ``presliding``: a small force sine below breakaway at rest, for sigma0 (and sigma1);
- ``rest``: zero force.

Knowledge flows forward inside the run (breakaway force -> pulse and presliding levels;
rough mass -> velocity-loop gain); the timing never changes, so a run's record is cut
into segments by tick alone (`Segment.start`, `Segment.ticks`). Standard library only:
it runs in the controller node.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields

from controller.law.base import RefSample


@dataclass(frozen=True)
class Window:
    """The axis' [safety] section: position window [m], speed [m/s] and force [N] limits
    (the node latches beyond them; the experiments stay inside by `margin` [m])."""

    x_min: float = -0.1
    x_max: float = 0.1
    v_max: float = 0.5
    force_limit: float = 5.0
    margin: float = -1.0  # < 0: 10 mm, or a tenth of the window if that is smaller

    def __post_init__(self) -> None:
        if self.margin < 0:
            object.__setattr__(self, "margin", min(0.01, 0.1 * (self.x_max - self.x_min)))
        for f in fields(self):
            if not math.isfinite(getattr(self, f.name)):
                raise ValueError(f"window {f.name} must be finite")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min {self.x_min:g} m must be below x_max {self.x_max:g} m")
        if self.v_max <= 0 or self.force_limit <= 0:
            raise ValueError("v_max and force_limit must be > 0")

    @property
    def centre(self) -> float:
        return 0.5 * (self.x_min + self.x_max)

    @property
    def force_max(self) -> float:
        """The largest force an experiment commands: 95 % of the node's limit."""
        return 0.95 * self.force_limit


@dataclass(frozen=True)
class IdentifySettings:
    """The experiments' knobs ([identify] in the axis file; SI units).

    ramp_rate [N/s]: breakaway ramp; v_detect [m/s]: the speed that counts as moving;
    v_lo [m/s]: the lowest Stribeck speed (below v0, above vc); n_speeds; accel [m/s^2]:
    the velocity profiles' acceleration; settle_distance / measure_distance [m] and
    settle_time / measure_time [s]: each Stribeck hold settles for the longer of the two,
    then measures; pulse_speed [m/s]; mass_hz, mass_periods; presliding_hz (tones),
    presliding_fraction (of the smaller breakaway force), presliding_periods; loop_kv:
    velocity-loop gain Kp = loop_kv m / dt; loop_wi [1/s]: its integral corner; rest [s].
    """

    ramp_rate: float = 1.0
    v_detect: float = 5e-4
    v_lo: float = 2e-4
    n_speeds: int = 14
    accel: float = 0.5
    settle_distance: float = 2e-4
    settle_time: float = 0.25
    measure_distance: float = 1e-4
    measure_time: float = 0.25
    pulse_speed: float = 0.08
    mass_hz: float = 3.0
    mass_periods: int = 3
    presliding_hz: tuple[float, ...] = (1.0, 2.0, 3.0)
    presliding_fraction: float = 0.3
    presliding_periods: int = 4
    loop_kv: float = 0.6
    loop_wi: float = 20.0
    rest: float = 0.3
    v_hi: float | None = None  # None: the largest the window and v_max allow

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for x in values:
                if x is not None and not (math.isfinite(x) and x > 0):
                    raise ValueError(f"identify.{f.name} must be finite and > 0, got {value!r}")
        if self.n_speeds < 2:
            raise ValueError("identify.n_speeds must be >= 2")
        if not 0 < self.presliding_fraction < 1:
            raise ValueError("identify.presliding_fraction must be in (0, 1)")
        if not 0 < self.loop_kv < 1:
            raise ValueError("identify.loop_kv must be in (0, 1) (discrete loop stability)")


@dataclass(frozen=True)
class Segment:
    """One move: kind, direction (+1 / -1), first tick, length in ticks, its parameters,
    and the extent [lo, hi] of positions it may reach relative to where it starts [m]."""

    kind: str
    direction: int
    start: int
    ticks: int
    params: dict[str, float] = field(default_factory=dict)
    extent: tuple[float, float] = (0.0, 0.0)
    origin: float = 0.0  # where it starts, nominally, relative to the plan's start [m]

    @property
    def end(self) -> int:
        return self.start + self.ticks

    def describe(self, dt: float) -> str:
        p = self.params
        s = "+" if self.direction > 0 else "-"
        what = {
            "rest": "zero force",
            "ramp": f"force ramp {s}{p.get('rate', 0):g} N/s until |v| > "
                    f"{p.get('v_detect', 0) * 1e3:g} mm/s, at most {p.get('f_max', 0):g} N",
            "pulse": f"force pulse {s} level {p.get('level', 0):g} to "
                     f"{p.get('speed', 0) * 1e3:g} mm/s, then brake",
            "stribeck": f"velocity hold {s}{p.get('speed', 0) * 1e3:.4g} mm/s (measure "
                        f"{p.get('measure', 0):.3g} s)",
            "mass": f"velocity {s}{p.get('speed', 0) * 1e3:.4g} mm/s x (1 + 0.5 sin 2 pi "
                    f"{p.get('hz', 0):g} Hz t)",
            "presliding": f"force sine {p.get('fraction', 0):g} x breakaway at "
                          f"{p.get('hz', 0):g} Hz",
        }[self.kind]
        lo, hi = self.origin + self.extent[0], self.origin + self.extent[1]
        return (f"{self.kind:10s} t={self.start * dt:8.3f} s  {self.ticks * dt:7.3f} s  "
                f"extent {lo * 1e3:+8.2f} .. {hi * 1e3:+8.2f} mm  {what}")


@dataclass(frozen=True)
class Plan:
    """The experiments in order, the window they were planned in and the start assumed."""

    segments: tuple[Segment, ...]
    dt: float
    window: Window
    settings: IdentifySettings
    x_start: float

    @property
    def ticks(self) -> int:
        return self.segments[-1].end if self.segments else 0

    @property
    def duration(self) -> float:
        return self.ticks * self.dt

    def reach(self) -> tuple[float, float]:
        """The lowest and highest position the plan needs, relative to the start (each
        segment starts where the previous pair of moves returned: back and forth)."""
        return (min(s.origin + s.extent[0] for s in self.segments),
                max(s.origin + s.extent[1] for s in self.segments))

    def fit_problem(self, x_start: float | None = None) -> str | None:
        """Why the plan does not fit the window from `x_start` (None: it fits)."""
        x0 = self.x_start if x_start is None else x_start
        lo, hi = self.reach()
        w = self.window
        if x0 + lo < w.x_min + w.margin or x0 + hi > w.x_max - w.margin:
            return (f"the plan needs x from {(x0 + lo) * 1e3:+.2f} to {(x0 + hi) * 1e3:+.2f} "
                    f"mm (start {x0 * 1e3:+.2f} mm), the window with its "
                    f"{w.margin * 1e3:g} mm margin allows {(w.x_min + w.margin) * 1e3:+.2f} "
                    f"to {(w.x_max - w.margin) * 1e3:+.2f} mm")
        return None

    def describe(self) -> list[str]:
        lo, hi = self.reach()
        lines = [f"{len(self.segments)} moves, {self.duration:.2f} s at "
                 f"{1 / self.dt:g} Hz; reach {lo * 1e3:+.2f} .. {hi * 1e3:+.2f} mm from the "
                 f"start {self.x_start * 1e3:+.2f} mm; window {self.window.x_min * 1e3:+g} .. "
                 f"{self.window.x_max * 1e3:+g} mm, v_max {self.window.v_max:g} m/s, force "
                 f"limit {self.window.force_limit:g} N"]
        lines += [seg.describe(self.dt) for seg in self.segments]
        return lines


def stribeck_speeds(s: IdentifySettings, v_hi: float) -> list[float]:
    """n_speeds log-spaced speeds from v_lo to v_hi [m/s]."""
    n = s.n_speeds
    r = math.log(v_hi / s.v_lo)
    return [s.v_lo * math.exp(r * i / (n - 1)) for i in range(n)]


def hold_times(s: IdentifySettings, v: float) -> tuple[float, float, float]:
    """(accelerate, settle, measure) times [s] of a Stribeck hold at speed v."""
    return (v / s.accel, max(s.settle_time, s.settle_distance / v),
            max(s.measure_time, s.measure_distance / v))


def hold_distance(s: IdentifySettings, v: float) -> float:
    """Distance a velocity hold at v covers (accelerate, hold, decelerate) [m], +10 %."""
    ta, ts, tm = hold_times(s, v)
    return 1.1 * (v * ta + v * (ts + tm))


def mass_distance(s: IdentifySettings, v: float) -> float:
    ta = v / s.accel
    return 1.1 * (v * ta + v * s.mass_periods / s.mass_hz)


def _largest_speed(room: float, s: IdentifySettings, v_max: float) -> float:
    """The largest speed <= v_max whose hold fits `room` (bisection: distance grows with v)."""
    lo, hi = 0.0, v_max
    if hold_distance(s, hi) <= room:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if hold_distance(s, mid) <= room:
            lo = mid
        else:
            hi = mid
    return lo


PULSE_GUARD = 0.02  # m: a pulse brakes once it has moved this far
RAMP_GUARD = 0.002  # m: a ramp counts as broken away once it has moved this far
PULSE_MAX_S = 0.6


class PlanError(ValueError):
    """A plan that does not fit the window (refused before anything moves)."""


def plan_experiments(window: Window, settings: IdentifySettings | None = None,
                     dt: float = 1e-3, x_start: float | None = None) -> Plan:
    """The experiments inside `window`, assuming the axis starts at `x_start` (default:
    the window's centre). PlanError if they cannot fit."""
    s = settings or IdentifySettings()
    w = window
    x0 = w.centre if x_start is None else x_start
    room = w.x_max - w.margin - x0  # the + move of each pair goes first, the - returns
    if not room > 0 or x0 - w.margin <= w.x_min:
        raise PlanError(f"the start {x0 * 1e3:+.2f} mm leaves no room inside the window "
                        f"{w.x_min * 1e3:+g} .. {w.x_max * 1e3:+g} mm with its "
                        f"{w.margin * 1e3:g} mm margin")
    v_cap = 0.8 * w.v_max
    v_hi = min(s.v_hi or v_cap, v_cap, _largest_speed(0.999 * room, s, v_cap))
    if not v_hi >= 20 * s.v_lo:
        raise PlanError(f"the window is too small for the Stribeck curve: from x = "
                        f"{x0 * 1e3:+.2f} mm there are {room * 1e3:.2f} mm of room, enough "
                        f"for speeds up to {v_hi * 1e3:.3g} mm/s; the plan needs at least "
                        f"20 x v_lo = {20 * s.v_lo * 1e3:.3g} mm/s (widen x_min / x_max, or "
                        "lower identify.v_lo)")
    n = lambda seconds: max(1, round(seconds / dt))  # noqa: E731
    segs: list[Segment] = []
    t = 0
    origin = 0.0

    def add(kind: str, direction: int, ticks: int, params: dict[str, float],
            extent: tuple[float, float], net: float = 0.0) -> None:
        nonlocal t, origin
        segs.append(Segment(kind, direction, t, ticks, params, extent, origin))
        t += ticks
        origin += net

    add("rest", 1, n(s.rest), {}, (0.0, 0.0))
    f_max = w.force_max
    side = min(room, x0 - w.margin - w.x_min)
    ramp_guard = min(RAMP_GUARD, 0.4 * side)
    ramp_s = f_max / s.ramp_rate + s.rest + 0.5
    for d in (1, -1):
        add("ramp", d, n(ramp_s), {"rate": s.ramp_rate, "v_detect": s.v_detect,
                                   "f_max": f_max, "guard": ramp_guard},
            (-ramp_guard * 2, ramp_guard * 2))
    v_p = min(s.pulse_speed, 0.5 * v_hi)
    guard = min(PULSE_GUARD, 0.6 * side)
    for level in (1, 2):
        for d in (1, -1):
            add("pulse", d, n(PULSE_MAX_S + 0.5 + s.rest),
                {"level": level, "speed": v_p, "guard": guard, "f_max": f_max},
                (-guard * 1.5, guard * 1.5))
    for v in stribeck_speeds(s, v_hi):
        ta, ts, tm = hold_times(s, v)
        for d in (1, -1):
            dist = hold_distance(s, v)
            add("stribeck", d, n(2 * ta + ts + tm + s.rest),
                {"speed": v, "accel": s.accel, "settle": ts, "measure": tm, "f_max": f_max},
                (0.0, dist) if d > 0 else (-dist, 0.0), d * dist / 1.1)
    v_m = 0.4 * v_hi
    while mass_distance(s, v_m) > 0.999 * room:
        v_m *= 0.9
    for d in (1, -1):
        dist = mass_distance(s, v_m)
        add("mass", d, n(2 * v_m / s.accel + s.mass_periods / s.mass_hz + s.rest),
            {"speed": v_m, "accel": s.accel, "hz": s.mass_hz, "periods": s.mass_periods,
             "f_max": f_max}, (0.0, dist) if d > 0 else (-dist, 0.0), d * dist / 1.1)
    add("rest", 1, n(1.0), {}, (0.0, 0.0))
    for hz in s.presliding_hz:
        add("presliding", 1, n(s.presliding_periods / hz),
            {"hz": hz, "fraction": s.presliding_fraction, "periods": s.presliding_periods},
            (-ramp_guard, ramp_guard))
        add("rest", 1, n(0.5), {}, (0.0, 0.0))
    plan = Plan(tuple(segs), dt, w, s, x0)
    problem = plan.fit_problem()
    if problem:
        raise PlanError(f"the plan does not fit the window: {problem}")
    return plan


# ---------------------------------------------------------------- the program


def velocity_profile(t: float, speed: float, accel: float, hold: float) -> tuple[float, float]:
    """Trapezoid (v_ref, a_ref) at local time t: accelerate to speed, hold, decelerate."""
    ta = speed / accel
    if t < 0:
        return 0.0, 0.0
    if t < ta:
        return accel * t, accel
    if t < ta + hold:
        return speed, 0.0
    if t < 2 * ta + hold:
        return speed - accel * (t - ta - hold), -accel
    return 0.0, 0.0


@dataclass
class Knowledge:
    """What the run has learnt so far (read by later segments, logged as telemetry)."""

    breakaway: dict[int, float] = field(default_factory=dict)  # direction -> force [N]
    accel: dict[tuple[int, int], float] = field(default_factory=dict)  # (level, dir) -> m/s^2
    force: dict[int, float] = field(default_factory=dict)  # level -> |force| [N]
    mass: float = float("nan")  # rough mass for the velocity loop [kg]
    guard_trips: int = 0

    def rough_mass(self) -> float:
        """m from the accelerations at two force levels: m = du / da (friction cancels)."""
        a1 = [self.accel[(1, d)] for d in (1, -1) if (1, d) in self.accel]
        a2 = [self.accel[(2, d)] for d in (1, -1) if (2, d) in self.accel]
        if not a1 or not a2 or 1 not in self.force or 2 not in self.force:
            return float("nan")
        da = sum(a2) / len(a2) - sum(a1) / len(a1)
        du = self.force[2] - self.force[1]
        if da > 0.05 * sum(a1) / len(a1):
            return du / da
        fs = min(self.breakaway.values())  # fall back: friction about half of breakaway
        return max(1e-6, (self.force[1] - 0.5 * fs) * len(a1) / sum(a1))


class IdentificationProgram:
    """The plan as a Controller: `step` at tick k runs the segment holding k.

    In the node every tick is stepped with its own tick (`step_at`); `step` counts ticks
    itself for the offline loop. Every segment ends at zero force; after the last tick
    the command is zero. A guard trip (the axis left its segment's extent) brakes and
    rests until the segment ends.
    """

    name = "identify"

    def __init__(self, plan: Plan,
                 on_segment: Callable[[int, Segment], None] | None = None) -> None:
        self.plan = plan
        self.dt = plan.dt
        self.on_segment = on_segment  # progress: called as each segment starts
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.know = Knowledge()
        self.index = -1
        self.seg_x0 = 0.0
        self.state: dict[str, float] = {}
        self.last_u = 0.0
        self.v_ref = 0.0
        self.refused: str | None = None

    # ---------------------------------------------------------------- interface
    def step(self, x: float, v: float, ref: RefSample | None = None) -> float:
        u = self.step_at(self.k, x, v)
        return u

    def step_at(self, tick: int, x: float, v: float) -> float:
        self.k = tick + 1
        if tick == 0:
            problem = self.plan.fit_problem(x)
            if problem:
                self.refused = problem
        if self.refused is not None:
            self.last_u = 0.0
            return 0.0
        segs = self.plan.segments
        while self.index + 1 < len(segs) and segs[self.index + 1].start <= tick:
            self.index += 1
            self.seg_x0 = x
            self.state = {}
            if segs[self.index].kind == "stribeck" and math.isnan(self.know.mass):
                self.know.mass = self.know.rough_mass()
            if self.on_segment is not None:
                self.on_segment(self.index, segs[self.index])
        if self.index < 0 or tick >= self.plan.ticks:
            self.last_u = 0.0
            return 0.0
        seg = segs[self.index]
        local = tick - seg.start
        if local == seg.ticks - 1:  # every segment ends at zero force
            u = 0.0
        else:
            u = getattr(self, f"_{seg.kind}")(seg, local * self.dt, x, v)
        f_max = self.plan.window.force_max
        u = max(-f_max, min(f_max, u))
        self.last_u = u
        return u

    def telemetry(self) -> dict[str, float]:
        k = self.know
        return {"segment": float(self.index), "v_ref": self.v_ref,
                "fs_pos": k.breakaway.get(1, float("nan")),
                "fs_neg": k.breakaway.get(-1, float("nan")),
                "m_rough": k.mass, "guard": float(k.guard_trips),
                "refused": float(self.refused is not None)}

    # ---------------------------------------------------------------- segments
    def _guarded(self, seg: Segment, x: float) -> bool:
        lo, hi = seg.extent
        dx = x - self.seg_x0
        if not self.state.get("tripped") and (dx < lo or dx > hi):
            self.state["tripped"] = 1.0
            self.know.guard_trips += 1
        return bool(self.state.get("tripped"))

    def _brake(self, v: float, force: float, v_stop: float) -> float:
        """Oppose the motion with `force` until |v| < v_stop, then zero (for good)."""
        if self.state.get("stopped") or abs(v) < v_stop:
            self.state["stopped"] = 1.0
            return 0.0
        return -math.copysign(force, v)

    def _rest(self, seg: Segment, t: float, x: float, v: float) -> float:
        self.v_ref = 0.0
        return 0.0

    def _ramp(self, seg: Segment, t: float, x: float, v: float) -> float:
        p, d = seg.params, seg.direction
        self.v_ref = 0.0
        if "done" in self.state:
            return 0.0
        u = d * p["rate"] * t
        moved = abs(x - self.seg_x0) > p["guard"]
        if d * v > p["v_detect"] or moved:
            self.know.breakaway[d] = abs(self.last_u)  # the force that broke it away
            self.state["done"] = 1.0
            return 0.0
        if abs(u) >= p["f_max"]:  # reached the limit without moving: give up
            self.state["done"] = 1.0
            return 0.0
        return u

    def _pulse_force(self, level: int, d: int, f_max: float) -> float | None:
        fs = self.know.breakaway.get(d)
        if fs is None:
            return None
        top = 0.9 * f_max
        if fs >= top:
            return None
        return fs + (0.35 if level == 1 else 0.9) * (top - fs)

    def _pulse(self, seg: Segment, t: float, x: float, v: float) -> float:
        p, d = seg.params, seg.direction
        level = int(p["level"])
        self.v_ref = 0.0
        u_p = self._pulse_force(level, d, p["f_max"])
        if u_p is None:
            return 0.0
        if "braking" in self.state:
            return self._brake(v, u_p, self.plan.settings.v_detect)
        speed = p["speed"]
        if "t_a" not in self.state and (d * v >= 0.25 * speed or t >= 0.2 * PULSE_MAX_S):
            self.state["t_a"], self.state["v_a"] = t, d * v  # past the breakaway transient
        if self._guarded(seg, x) or d * v >= speed or t >= PULSE_MAX_S:
            t_a = self.state.get("t_a", t)
            if t > t_a and d * v > self.state["v_a"]:  # the acceleration after breakaway
                self.know.accel[(level, d)] = (d * v - self.state["v_a"]) / (t - t_a)
                self.know.force[level] = (self.know.force.get(level, u_p) + u_p) / 2
            self.state["braking"] = 1.0
            return self._brake(v, u_p, self.plan.settings.v_detect)
        return d * u_p

    def _velocity_loop(self, v: float, v_ref: float, a_ref: float, f_max: float) -> float:
        """PI on velocity, Kp = kv m / dt, Ki = Kp wi, with the rough mass's acceleration
        feed-forward; the integral stops while the output saturates."""
        s = self.plan.settings
        m = self.know.mass
        if not (math.isfinite(m) and m > 0):
            return 0.0
        kp = s.loop_kv * m / self.dt
        e = v_ref - v
        integral = self.state.get("i", 0.0)
        u = m * a_ref + kp * (e + s.loop_wi * integral)
        if abs(u) < f_max or (u > 0) != (e > 0):
            integral += e * self.dt
            self.state["i"] = integral
        return u

    def _stribeck(self, seg: Segment, t: float, x: float, v: float) -> float:
        p, d = seg.params, seg.direction
        hold = p["settle"] + p["measure"]
        if self._guarded(seg, x):
            self.v_ref = 0.0
            return self._brake(v, 0.5 * p["f_max"], self.plan.settings.v_detect)
        if t >= 2 * p["speed"] / p["accel"] + hold:  # profile done: let it stop
            self.v_ref = 0.0
            return 0.0
        vr, ar = velocity_profile(t, p["speed"], p["accel"], hold)
        self.v_ref = d * vr
        return self._velocity_loop(v, d * vr, d * ar, p["f_max"])

    def _mass(self, seg: Segment, t: float, x: float, v: float) -> float:
        p, d = seg.params, seg.direction
        hold = p["periods"] / p["hz"]
        if self._guarded(seg, x):
            self.v_ref = 0.0
            return self._brake(v, 0.5 * p["f_max"], self.plan.settings.v_detect)
        ta = p["speed"] / p["accel"]
        if t >= 2 * ta + hold:
            self.v_ref = 0.0
            return 0.0
        vr, ar = velocity_profile(t, p["speed"], p["accel"], hold)
        if ta <= t < ta + hold:
            w = 2 * math.pi * p["hz"]
            vr += 0.5 * p["speed"] * math.sin(w * (t - ta))
            ar += 0.5 * p["speed"] * w * math.cos(w * (t - ta))
        self.v_ref = d * vr
        return self._velocity_loop(v, d * vr, d * ar, p["f_max"])

    def _presliding(self, seg: Segment, t: float, x: float, v: float) -> float:
        p = seg.params
        self.v_ref = 0.0
        fs = min(self.know.breakaway.values()) if len(self.know.breakaway) == 2 else None
        if fs is None or self._guarded(seg, x):
            return 0.0
        return p["fraction"] * fs * math.sin(2 * math.pi * p["hz"] * t)


class ExperimentLaw:
    """The program behind the controller node's law interface (`controller.node`'s
    ControlLaw: step(tick, x, v) -> (u, xd, vd, xd_nom), reset, telemetry_keys): the node
    steps it at the drive's tick, with its limits, faults and record as for any law."""

    def __init__(self, plan: Plan,
                 on_segment: Callable[[int, Segment], None] | None = None) -> None:
        self.plan = plan
        self.dt = plan.dt
        self.controller = IdentificationProgram(plan, on_segment)
        self.telemetry_keys = list(self.controller.telemetry())

    def reset(self) -> None:
        """A re-arm after a fault does not resume an identification: zero force on."""
        self.controller.refused = "re-armed after a fault: the identification does not resume"

    def step(self, tick: int, x: float, v: float) -> tuple[float, float, float, float]:
        u = self.controller.step_at(tick, x, v)
        return u, 0.0, self.controller.v_ref, 0.0
