"""The thesis' results table as data: cases, claims, measurements, report.

The claims are the thesis' own (chapters 2, 3 and 5; stated in each `Case`, with the
figure they come from, so the report stands without the thesis at hand).

Each `Case` is one simulation of the thesis (chapters 2, 3, 5) with the claims its text
makes, each claim a bound on one measured figure. "About X" / "~X" in the thesis is read
as "of the order of X": within [X/2, 2X]; where a tighter band is set (the step's
hunting, 6.5 +/- 1 cm) that band is used. A claim that this model does not reproduce
carries `reproduces=False` and the reason with numbers; the tests expect it to fail
(strict xfail), so a change that makes it reproduce is noticed too.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.bench.closed_loop import Trace
from controller.bench.metrics import ESTIMATES, estimate_drift, stick_episodes, summarize
from controller.bench.scenario import Scenario, run_scenario
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.runtime.records import atomic_write_text
from plant_emulator.plant.params import variant


@dataclass(frozen=True)
class Claim:
    """The thesis says `text`; we check low <= measured[metric] <= high."""

    text: str
    metric: str
    low: float = -math.inf
    high: float = math.inf
    reproduces: bool = True
    why_not: str = ""

    def holds(self, measured: dict[str, float]) -> bool:
        value = measured[self.metric]
        return math.isfinite(value) and self.low <= value <= self.high

    def bound_text(self) -> str:
        if self.low == -math.inf:
            return f"{self.metric} <= {self.high:g}"
        if self.high == math.inf:
            return f"{self.metric} >= {self.low:g}"
        return f"{self.low:g} <= {self.metric} <= {self.high:g}"


def about(text: str, metric: str, value: float, **kw: object) -> Claim:
    """'About value': of the order of value, within [value / 2, 2 value]."""
    return Claim(text, metric, value / 2.0, value * 2.0, **kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Case:
    key: str
    figure: str
    thesis: str
    scenario: Scenario
    claims: tuple[Claim, ...]
    hysteresis_plot: bool = False


def measure(trace: Trace, vc: float = 1e-4) -> dict[str, float]:
    """Every figure a claim may refer to."""
    m = dataclasses.asdict(summarize(trace, vc))
    t_end = float(trace["t"][-1] + trace.dt)
    episodes = stick_episodes(trace, vc)
    late = [ep for ep in episodes if ep[0] >= t_end / 2]
    m["late_stick_episodes"] = float(len(late))
    steady = [abs(ep[2]) for ep in episodes if ep[0] >= 0.4 * t_end]
    m["hunting_amplitude_m"] = float(np.mean(steady)) if steady else 0.0
    stuck = [ep for ep in episodes if ep[0] >= 1.0
             and (ep[1] - ep[0] >= 5.0 or ep[1] >= t_end - 2 * trace.dt)]
    m["stuck_at_s"] = stuck[0][0] if stuck else math.nan
    m["stuck_error_m"] = abs(stuck[0][2]) if stuck else math.nan
    m["estimate_drift"] = estimate_drift(trace)
    if all(n in trace.columns for n in ESTIMATES):
        m["max_abs_estimate"] = float(max(np.max(np.abs(trace[n])) for n in ESTIMATES))
    h = slice(len(trace["t"]) // 2, None)
    m["peak_position_ratio"] = float(np.max(np.abs(trace["x"][h]))
                                     / max(np.max(np.abs(trace["xd_nom"][h])), 1e-12))
    return m


def _sc(task: str, controller: str, duration: float, pe: tuple[Tone, ...] = (),
        plant: str = "nominal", **params: float) -> Scenario:
    return Scenario(task=task, controller=controller, duration=duration, pe=pe,
                    plant=variant(plant), params=ControllerParams(**params),  # type: ignore[arg-type]
                    variant=plant, overrides=dict(params))


NO_STICK_SLIP = Claim("no stick-slip / hunting after the transient", "late_stick_episodes",
                      high=0.0)
PE1 = (Tone(0.01, 2.0),)
PE_STEP = (Tone(0.02, 5.0),)

DRIFT_NOT_SEEN = (
    "with Gamma = 10 I, Q = I (and Gamma 1..100, theta0 0 / true / +50 %) the estimates "
    "do not drift and the mass never sticks: at constant sliding the unmodelled friction "
    "is zero, so nothing drives the drift within the run")

ROBUST_DRIFT = (
    "with the 10 Hz actuator lag, v0 +10 % and alpha1(t) together, b_hat and alpha0_hat "
    "drift linearly (to -2.8 and -1.5 at 200 s) while tracking stays good (no hunting, "
    "error ~ p.e.); sigma-modification 0.1 bounds them (row t3_robust_sigma)")

CASES: tuple[Case, ...] = (
    # ---- chapter 2: PID baseline and the two detuned static compensators
    Case("t1_pid", "fig 2-7", "stick-slip, errors >= 5 cm", _sc("ramp", "pid", 50.0), (
        Claim("errors of at least five centimetres", "max_abs_error_m", low=0.05),
        Claim("repeated stick phases (limit cycle)", "late_stick_episodes", low=2.0))),
    Case("t2_pid", "fig 2-8", "mass stays stuck, error ~ task (5 cm)",
         _sc("sine", "pid", 50.0), (
             Claim("mass essentially stays stuck", "stick_fraction", low=0.9),
             about("error on the order of the task, 5 cm", "max_abs_error_m", 0.05))),
    Case("t3_pid", "fig 2-9", "hunting, ~6.5 cm steady amplitude", _sc("step", "pid", 100.0), (
        Claim("hunting amplitude about 6.5 cm (+/- 1 cm)", "hunting_amplitude_m", 0.055,
              0.075),
        Claim("the limit cycle persists", "late_stick_episodes", low=2.0))),
    *(Case(f"t{i}_static_m10", "fig 2-10", "-10 %: no stick-slip on ramp and step",
           _sc(name, "static", 50.0, detune=-0.1), (NO_STICK_SLIP,))
      for i, name in ((1, "ramp"), (3, "step"))),
    Case("t2_static_m10", "fig 2-10", "-10 %: sine error 2 cm",
         _sc("sine", "static", 50.0, detune=-0.1),
         (about("error is 2 centimetres", "max_abs_error_m", 0.02),)),
    *(Case(f"t{i}_static_p50", "fig 2-10", "+50 %: errors about 20 cm on all three tasks",
           _sc(name, "static", 50.0, detune=0.5),
           (about("tracking errors about twenty centimetres", "max_abs_error_m", 0.20),))
      for i, name in ((1, "ramp"), (2, "sine"), (3, "step"))),
    # ---- z-observer compensator, parameters +50 % (fig 2-11; compared in chapter 5.2)
    Case("t1_observer", "fig 2-11", "no stick-slip, ~0.5 cm oscillation about the ramp",
         _sc("ramp", "observer", 50.0),
         (NO_STICK_SLIP, about("oscillation of about half a centimetre", "max_abs_error_m",
                               0.005))),
    Case("t2_observer", "fig 2-11", "sine errors ~10 %, ~0.5 cm", _sc("sine", "observer", 50.0),
         (about("errors of about half a centimetre", "max_abs_error_m", 0.005),)),
    Case("t3_observer", "fig 2-11", "no hunting, ~1 cm error", _sc("step", "observer", 50.0), (
        Claim("hunting eliminated", "late_stick_episodes", high=0.0),
        about("errors of about one centimetre", "max_abs_error_m", 0.01, reproduces=False,
              why_not="the unit step drives the observer term sigma1 k (xd - x) (4.7 kN "
                      "at 1 m error) into the 1 kN force limit: a limit cycle with ~37 cm "
                      "error, also at dt = 0.1 ms"))),
    # ---- chapter 3: adaptive compensator without p.e.
    Case("t1_adaptive_nope", "fig 3-5", "good at first, sticks after ~25 s, estimates drift",
         _sc("ramp", "adaptive", 50.0), (
             about("sticks after about 25 s", "stuck_at_s", 25.0, reproduces=False,
                   why_not=DRIFT_NOT_SEEN),
             Claim("two estimates grow", "estimate_drift", low=0.1, reproduces=False,
                   why_not=DRIFT_NOT_SEEN))),
    Case("t2_adaptive_nope", "fig 3-6", "sticks longer and longer, stuck at ~27 s",
         _sc("sine", "adaptive", 50.0), (
             about("stuck for good at about 27 s", "stuck_at_s", 27.0, reproduces=False,
                   why_not=DRIFT_NOT_SEEN),)),
    Case("t2b_adaptive_nope", "fig 3-8", "natural p.e. suffices, estimates steady",
         _sc("sine_fast", "adaptive", 50.0), (
             Claim("estimates steady", "estimate_drift", high=0.05),
             Claim("tracks without sticking", "stick_fraction", high=0.05))),
    Case("t3_adaptive_nope", "fig 3-7", "stuck with ~10 cm error at ~3 s",
         _sc("step", "adaptive", 50.0), (
             about("stuck at about 3 s", "stuck_at_s", 3.0, reproduces=False,
                   why_not="the step's estimates do drift (alpha0_hat 0.84 -> 0.20 over "
                           "100..500 s) but the mass sticks for good only at ~840 s, 10 um "
                           "from the target"),
             about("with about 10 cm error", "stuck_error_m", 0.10, reproduces=False,
                   why_not="see above: no early stick"))),
    # ---- chapter 5.1: adaptive compensator with p.e.
    Case("t1_adaptive_pe", "fig 5-1, 5-2", "p.e. 1 cm 2 Hz: no stick-slip, ~1 cm, ~2.5 N",
         _sc("ramp", "adaptive", 50.0, PE1), (
             NO_STICK_SLIP,
             about("about 1 cm oscillation", "max_abs_error_m", 0.01),
             about("control about 2.5 N", "max_abs_force_n", 2.5))),
    Case("t2_adaptive_pe", "fig 5-3, 5-4", "p.e. 1 cm 2 Hz: tracks, ~1 cm oscillation",
         _sc("sine", "adaptive", 50.0, PE1), (
             Claim("the mass does not stay stuck", "stick_fraction", high=0.05),
             about("about 1 cm oscillation", "max_abs_error_m", 0.01),
             about("control about 2.5 N", "max_abs_force_n", 2.5))),
    Case("t3_adaptive_pe", "fig 5-6, 5-7", "p.e. 2 cm 5 Hz: no hunting, ~2 %, ~20 N",
         _sc("step", "adaptive", 50.0, PE_STEP), (
             Claim("hunting eliminated", "late_stick_episodes", high=0.0),
             about("about 2 % oscillation", "max_abs_error_m", 0.02),
             about("control about 20 N", "max_abs_force_n", 20.0))),
    # ---- chapter 5.2: two-tone p.e., estimates start +50 %
    Case("t1_two_tone", "fig 5-8", "two-tone p.e., +50 % start: ~0.5 cm",
         _sc("ramp", "adaptive", 50.0, (Tone(0.0025, 2.0), Tone(0.0025, 3.0)),
             theta0_scale=1.5),
         (NO_STICK_SLIP, about("tracking errors about 0.5 cm", "max_abs_error_m", 0.005))),
    Case("t2_two_tone", "fig 5-8", "two-tone p.e., +50 % start: ~0.5 cm",
         _sc("sine", "adaptive", 50.0, (Tone(0.004, 2.0), Tone(0.001, 5.0)),
             theta0_scale=1.5),
         (about("tracking errors about 0.5 cm", "max_abs_error_m", 0.005),)),
    Case("t3_two_tone", "fig 5-8", "two-tone p.e., +50 % start: ~0.5 cm",
         _sc("step", "adaptive", 50.0, (Tone(0.005, 10.0), Tone(0.001, 5.0)),
             theta0_scale=1.5),
         (NO_STICK_SLIP, about("tracking errors about 0.5 cm", "max_abs_error_m", 0.005))),
    # ---- chapter 5.3: robustness (v0 +10 %, alpha1(t), 10 Hz actuator together)
    Case("t3_robust", "fig 5-9", "step + 4 cm 5 Hz p.e.: no hunting, bounded estimates",
         _sc("step", "adaptive", 200.0, (Tone(0.04, 5.0),), plant="combined_5_3"), (
             Claim("hunting eliminated", "late_stick_episodes", high=0.0),
             Claim("estimates do not grow unbounded", "estimate_drift", high=0.1,
                   reproduces=False, why_not=ROBUST_DRIFT))),
    Case("t3_robust_sigma", "beyond the thesis",
         "fig 5-9 case with sigma-modification 0.1: bounded estimates",
         _sc("step", "adaptive", 200.0, (Tone(0.04, 5.0),), plant="combined_5_3",
             sigma_mod=0.1), (
             Claim("hunting eliminated", "late_stick_episodes", high=0.0),
             Claim("estimates settle", "estimate_drift", high=0.05))),
    Case("t3_robust_lorentz", "eq. 2.16 (ch. 2)",
         "step + 4 cm 5 Hz p.e., Lorentz Stribeck curve: no hunting, bounded estimates",
         _sc("step", "adaptive", 200.0, (Tone(0.04, 5.0),), plant="lorentz_stribeck"), (
             Claim("hunting eliminated", "late_stick_episodes", high=0.0),
             Claim("estimates do not grow unbounded", "estimate_drift", high=0.1))),
    Case("t1_robust", "fig 5-10", "ramp + 3 cm 5 Hz + 2 cm 10 Hz: performs well",
         _sc("ramp", "adaptive", 100.0, (Tone(0.03, 5.0), Tone(0.02, 10.0)),
             plant="combined_5_3"),
         (NO_STICK_SLIP,)),
    Case("t2_robust", "fig 5-10", "sine + 0.5 cm 1 Hz + 0.5 cm 6 Hz: peaks ~50 %",
         _sc("sine", "adaptive", 100.0, (Tone(0.005, 1.0), Tone(0.005, 6.0)),
             plant="combined_5_3"),
         (about("about 50 percent of the desired peaks", "peak_position_ratio", 0.5,
                reproduces=False,
                why_not="ours tracks the peaks (ratio ~1) but alpha0_hat drifts up "
                        "linearly (1.0 -> 2.2 in 55 s) and bursts at ~60 s with a 10 cm "
                        "excursion (peak ratio 2.9)"),)),
    Case("t2_robust_sigma", "beyond the thesis",
         "fig 5-10 sine case with sigma-modification 0.1: tracks, bounded estimates",
         _sc("sine", "adaptive", 100.0, (Tone(0.005, 1.0), Tone(0.005, 6.0)),
             plant="combined_5_3", sigma_mod=0.1), (
             Claim("estimates settle", "estimate_drift", high=0.05),
             about("tracks to about the p.e. size, 1 cm", "max_abs_error_m", 0.01))),
    # ---- long runs: estimates bounded with p.e.
    Case("t2_long_pe", "ch 5 (500 s)", "p.e.: estimates bounded over long runs",
         _sc("sine", "adaptive", 500.0, PE1, theta0_scale=1.5), (
             Claim("estimates settle (second half)", "estimate_drift", high=0.05),
             Claim("estimates bounded", "max_abs_estimate", high=5.0))),
    Case("t3_long_pe", "ch 5 (500 s)", "p.e.: estimates bounded over long runs",
         _sc("step", "adaptive", 500.0, PE_STEP), (
             Claim("estimates settle (second half)", "estimate_drift", high=0.05),
             Claim("estimates bounded", "max_abs_estimate", high=5.0),
             Claim("no hunting", "late_stick_episodes", high=0.0)),
         hysteresis_plot=False),
)
# fig. 5-5: the hysteresis plot comes from the sine with p.e.
CASES = tuple(dataclasses.replace(c, hysteresis_plot=True) if c.key == "t2_adaptive_pe" else c
              for c in CASES)


@dataclass
class Outcome:
    case: Case
    measured: dict[str, float]
    holds: list[bool] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        unexpected = [c for c, ok in zip(self.case.claims, self.holds, strict=True)
                      if ok != c.reproduces]
        if unexpected:
            return "UNEXPECTED"
        if all(self.holds):
            return "reproduced"
        return "not reproduced" if not any(self.holds) else "partly reproduced"


def run_case(case: Case, out_dir: str | None = None) -> Outcome:
    """Simulate one case, measure it, optionally write its plots; picklable worker."""
    trace, _ = run_scenario(case.scenario)
    m = measure(trace, case.scenario.plant.vc)
    if out_dir is not None:
        from controller.analysis.plots import plot_hysteresis, plot_trace  # workers only

        title = f"{case.key} ({case.figure}): {case.thesis}"
        plot_trace(trace, Path(out_dir) / f"{case.key}.png", title, case.scenario.plant)
        if case.hysteresis_plot:
            plot_hysteresis(trace, Path(out_dir) / f"{case.key}_hysteresis.png",
                            f"{case.key}: friction and estimate vs velocity (fig 5-5)",
                            t_from=case.scenario.duration / 2)
    return Outcome(case, m, [c.holds(m) for c in case.claims])


def run_all(cases: tuple[Case, ...] = CASES, out_dir: str | Path | None = None,
            workers: int | None = None,
            progress: Callable[[float], None] | None = None) -> list[Outcome]:
    """All cases, in parallel over cores (longest first for a balanced pool); `progress`
    gets the share of the simulated seconds done as each case finishes."""
    out = str(out_dir) if out_dir is not None else None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    order = sorted(range(len(cases)), key=lambda i: -cases[i].scenario.duration)
    total = sum(c.scenario.duration for c in cases)
    n = workers or os.cpu_count() or 1
    by_index: dict[int, Outcome] = {}
    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = {pool.submit(run_case, cases[i], out): i for i in order}
        done = 0.0
        for fut in as_completed(futures):
            i = futures[fut]
            by_index[i] = fut.result()
            done += cases[i].scenario.duration
            if progress is not None:
                progress(done / total)
    return [by_index[i] for i in range(len(cases))]


def _fmt(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.4g}"


def write_report(outcomes: list[Outcome], out_dir: str | Path, wall_s: float) -> Path:
    """report.md: one row per case, thesis vs ours, verdict, and the claim details."""
    out = Path(out_dir)
    lines = [
        "# Reproduction of the thesis' results (Misovec 1997, chapters 2, 3, 5)",
        "",
        f"{len(outcomes)} cases, {wall_s:.0f} s wall time. Errors are to the nominal "
        "trajectory (without p.e.) over the second half of each run; 'about X' is read as "
        "[X/2, 2X]. Plots: `<case>.png`. The thesis' model, tasks and claims are restated "
        "in docs/thesis.md of friction-hil.",
        "",
        "| case | thesis figure | thesis | ours | verdict |",
        "|---|---|---|---|---|",
    ]
    for o in outcomes:
        m = o.measured
        ours = (f"max e {100 * m['max_abs_error_m']:.2f} cm, rms {100 * m['rms_error_m']:.2f} "
                f"cm, stick {m['stick_fraction']:.2f}, late sticks "
                f"{m['late_stick_episodes']:.0f}, max u {m['max_abs_force_n']:.2g} N")
        if "max_abs_estimate" in m:
            ours += f", drift {m['estimate_drift']:.3f}"
        lines.append(f"| [{o.case.key}]({o.case.key}.png) | {o.case.figure} | "
                     f"{o.case.thesis} | {ours} | {o.verdict} |")
    lines += ["", "## Claims", ""]
    for o in outcomes:
        lines.append(f"### {o.case.key} ({o.case.figure})")
        lines.append("")
        for c, ok in zip(o.case.claims, o.holds, strict=True):
            mark = "holds" if ok else "does NOT hold"
            lines.append(f"- \"{c.text}\": {c.bound_text()}, measured "
                         f"{_fmt(o.measured[c.metric])}: {mark}"
                         + (f" (known: {c.why_not})" if not c.reproduces else ""))
        if o.case.hysteresis_plot:
            lines.append(f"- hysteresis plot (fig 5-5): [{o.case.key}_hysteresis.png]"
                         f"({o.case.key}_hysteresis.png)")
        lines.append("")
    return atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
