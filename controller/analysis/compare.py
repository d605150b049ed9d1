"""Float reference vs fixed-point step: closed-loop tracking, per-step force error against
its a-priori budget (`controller.analysis.error_budget`), and the word-length sweep.

Two kinds of comparison (the float reference, the fixed-point model and the C step must
agree):

* closed loop: the float `AdaptiveCompensator` (p.e. in the reference) and the fixed step
  (Python model or, with ``c_step``, the C library; p.e. generated inside) each control the
  plant; their tracking errors are compared (they may differ in detail: stick-slip is
  sensitive to 1 uN, but not in level);
* shadow: along the fixed loop a float compensator is fed the *same* quantised
  measurements, so the force difference per step is the fixed-point arithmetic alone,
  checked against `error_budget`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controller.analysis.error_budget import LSB_F, error_budget
from controller.bench.closed_loop import Trace, run_closed_loop
from controller.bench.metrics import summarize
from controller.fixed.compensator import FixedAdaptiveCompensator, fixed_params
from controller.fixed.qformat import FACC, FX
from controller.law.adaptive import AdaptiveCompensator
from controller.law.base import RefSample
from controller.law.params import ControllerParams
from controller.law.reference import PersistentExcitation, Reference, Tone
from controller.law.reference import task as task_by_name
from controller.law.regressor import regressor
from controller.runtime.records import write_json
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant

TRACKING_REL_TOL = 0.05  # fixed RMS tracking error within 5 % of the float one ...
TRACKING_ABS_TOL = 2e-4  # ... or 0.2 mm, whichever is larger

# --------------------------------------------------------------------------- shadow


class Shadowed:
    """Controller wrapper: the fixed step controls; a float AdaptiveCompensator, fed the
    same quantised measurement and the p.e.-augmented reference, runs alongside."""

    def __init__(self, fixed: FixedAdaptiveCompensator, params: ControllerParams,
                 pe: tuple[Tone, ...]) -> None:
        self.fixed = fixed
        self.dt = fixed.dt
        self.shadow = AdaptiveCompensator(params, fixed.dt)
        self.pe = PersistentExcitation(pe)
        self.k = 0
        self.rec: dict[str, list[float]] = {n: [] for n in SHADOW_COLUMNS}

    def reset(self) -> None:
        self.fixed.reset()
        self.shadow.reset()
        self.k = 0
        self.rec = {n: [] for n in SHADOW_COLUMNS}

    def step(self, x: float, v: float, ref: RefSample) -> float:
        u = self.fixed.step(x, v, ref)
        # the shadow sees the 21-bit words (the wire's), whatever vel_frac the fixed uses
        xq, vq = FX.to_float(FX.to_raw(x)), FX.to_float(FX.to_raw(v))
        e = self.pe.sample(self.k * self.dt)
        rf = RefSample(ref.xd + e.xd, ref.vd + e.vd, ref.ad + e.ad)
        th_pre = self.shadow.theta
        uf = self.shadow.step(xq, vq, rf)
        r = self.rec
        for name, value in (("x", xq), ("v", vq), ("xd", rf.xd), ("vd", rf.vd),
                            ("ad", rf.ad), ("u_float", uf), ("u_fixed", u),
                            ("integral", self.shadow.pid.integral), ("s", self.shadow.last_s),
                            ("b_pre", th_pre[0]), ("a0_pre", th_pre[1]),
                            ("a1_pre", th_pre[2])):
            r[name].append(value)
        for i, name in enumerate(("b", "a0", "a1")):
            r[f"{name}_float"].append(self.shadow.theta[i])
            r[f"{name}_fixed"].append(FACC.to_float(self.fixed.state.theta[i]))
        self.k += 1
        return u

    def telemetry(self) -> dict[str, float]:
        return self.fixed.telemetry()

    def record(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.rec.items()}


SHADOW_COLUMNS = ("x", "v", "xd", "vd", "ad", "u_float", "u_fixed", "integral", "s",
                  "b_pre", "a0_pre", "a1_pre", "b_float", "a0_float", "a1_float",
                  "b_fixed", "a0_fixed", "a1_fixed")

# --------------------------------------------------------------------------- runs


def _fixed_controller(params: ControllerParams, dt: float, pe: tuple[Tone, ...],
                      c_step: bool, theta_frac: int, vel_frac: int,
                      c_library: str | Path | None = None) -> FixedAdaptiveCompensator:
    if c_step:
        if (theta_frac, vel_frac) != (FACC.frac_bits, FX.frac_bits):
            raise ValueError("the C step has the default word lengths only")
        from controller.fixed.c_step import CFixedCompensator, CStep
        return CFixedCompensator(params, dt, pe, step=CStep(c_library))  # type: ignore[return-value]
    return FixedAdaptiveCompensator(params, dt, pe, theta_frac=theta_frac, vel_frac=vel_frac)


def run_float(task: str, pe: tuple[Tone, ...], duration: float,
              params: ControllerParams | None = None, plant: PlantParams | None = None,
              dt: float = 1e-3) -> Trace:
    """The float reference in closed loop (p.e. in the reference)."""
    ref = Reference(task_by_name(task), PersistentExcitation(tuple(pe)))
    return run_closed_loop(AdaptiveCompensator(params, dt), Plant(plant), ref, duration)


def run_fixed(task: str, pe: tuple[Tone, ...], duration: float,
              params: ControllerParams | None = None, plant: PlantParams | None = None,
              dt: float = 1e-3, *, c_step: bool = False, theta_frac: int = FACC.frac_bits,
              vel_frac: int = FX.frac_bits, c_library: str | Path | None = None
              ) -> tuple[Trace, dict[str, np.ndarray]]:
    """The fixed step in closed loop (p.e. inside), with the float shadow's record.
    `c_step`: the C library (`c_library`, default: built into firmware_ref/build/)."""
    p = params or ControllerParams()
    fixed = _fixed_controller(p, dt, tuple(pe), c_step, theta_frac, vel_frac, c_library)
    ctrl = Shadowed(fixed, p, tuple(pe))
    trace = run_closed_loop(ctrl, Plant(plant), Reference(task_by_name(task)), duration)
    return trace, ctrl.record()


def _stats(d: np.ndarray) -> dict[str, float]:
    return {"max_n": float(np.max(np.abs(d))), "rms_n": float(np.sqrt(np.mean(d * d))),
            "max_lsb": float(np.max(np.abs(d)) / LSB_F),
            "rms_lsb": float(np.sqrt(np.mean(d * d)) / LSB_F)}


def tracking_ok(rms_fixed: float, rms_float: float) -> bool:
    """Within 5 % of the float RMS tracking error, or 0.2 mm, whichever is larger."""
    return abs(rms_fixed - rms_float) <= max(TRACKING_REL_TOL * rms_float, TRACKING_ABS_TOL)


def shadow_summary(rec: dict[str, np.ndarray], budget: dict[str, np.ndarray]
                   ) -> dict[str, object]:
    """Force and estimate differences of a shadow record against their budget."""
    du = rec["u_fixed"] - rec["u_float"]
    dth = np.vstack([rec[f"{c}_fixed"] - rec[f"{c}_float"] for c in ("b", "a0", "a1")])
    return {
        "force_diff": _stats(du),
        "force_budget_max_n": float(np.max(budget["u"])),
        "force_budget_max_lsb": float(np.max(budget["u"]) / LSB_F),
        "force_within_budget": bool(np.all(np.abs(du) <= budget["u"])),
        "force_worst_ratio": float(np.max(np.abs(du) / budget["u"])),
        "theta_diff_max": [float(x) for x in np.max(np.abs(dth), axis=1)],
        "theta_budget_max": [float(x) for x in np.max(budget["theta"], axis=1)],
        "theta_within_budget": bool(np.all(np.abs(dth) <= budget["theta"])),
    }


def run_compare(task: str, pe: tuple[Tone, ...] = (), duration: float = 50.0, *,
                params: ControllerParams | None = None, plant: PlantParams | None = None,
                dt: float = 1e-3, c_step: bool = False, c_library: str | Path | None = None,
                out_dir: str | Path | None = None,
                sweep: bool = False, sweep_duration: float | None = None,
                theta_fracs: tuple[int, ...] = (40, 32, 28, 24, 20, 16),
                vel_fracs: tuple[int, ...] = (21, 18, 16, 14, 12, 10),
                progress: Callable[[float], None] | None = None) -> dict[str, object]:
    """Float vs fixed on one task: closed-loop tracking, shadow force difference and its
    budget, estimates; optional word-length sweep; writes compare.png / compare.json to
    `out_dir` if given. Returns the JSON-ready summary."""
    p = params or ControllerParams()
    pe = tuple(pe)
    t0 = time.perf_counter()
    fp = fixed_params(p, dt, pe)  # fails fast on a value that does not fit its format
    tr_f = run_float(task, pe, duration, p, plant, dt)
    tr_x, rec = run_fixed(task, pe, duration, p, plant, dt, c_step=c_step, c_library=c_library)
    budget = error_budget(rec, fp, p, dt, pe)
    m_f = dataclasses.asdict(summarize(tr_f))
    m_x = dataclasses.asdict(summarize(tr_x))
    names = ("b_hat", "alpha0_hat", "alpha1_hat")
    summary: dict[str, object] = {
        "task": task, "pe": [dataclasses.asdict(t) for t in pe], "duration_s": duration,
        "rate_hz": 1.0 / dt, "fixed_step": "C (libfc.so)" if c_step else "Python model",
        "tracking": {
            "rms_error_float_m": m_f["rms_error_m"], "rms_error_fixed_m": m_x["rms_error_m"],
            "rms_error_diff_m": m_x["rms_error_m"] - m_f["rms_error_m"],
            "rms_error_rel_diff": (m_x["rms_error_m"] - m_f["rms_error_m"])
            / m_f["rms_error_m"],
            "max_abs_error_float_m": m_f["max_abs_error_m"],
            "max_abs_error_fixed_m": m_x["max_abs_error_m"],
            "max_abs_force_float_n": m_f["max_abs_force_n"],
            "max_abs_force_fixed_n": m_x["max_abs_force_n"],
            "within_tolerance": tracking_ok(m_x["rms_error_m"], m_f["rms_error_m"]),
            "max_abs_position_diff_m": float(np.max(np.abs(tr_x["x"] - tr_f["x"]))),
        },
        "shadow": shadow_summary(rec, budget),
        "estimates_final": {
            "float": {n: float(tr_f[n][-1]) for n in names},
            "fixed": {n: float(tr_x[n][-1]) for n in names},
        },
        "estimates": _estimate_samples(tr_f, tr_x, names),
        "controller_params": dataclasses.asdict(p),
    }
    if sweep:
        summary["sweep"] = word_length_sweep(task, pe, sweep_duration or duration, p, plant,
                                             dt, theta_fracs, vel_fracs,
                                             rms_float=m_f["rms_error_m"], progress=progress)
    summary["wall_time_s"] = time.perf_counter() - t0
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        plot_compare(tr_f, tr_x, rec, budget, out / "compare.png",
                     f"float vs fixed, task {task}" + pe_text(pe))
        write_json(out / "compare.json", summary)
        summary["files"] = [str(out / "compare.png"), str(out / "compare.json")]
    return summary


def _estimate_samples(tr_f: Trace, tr_x: Trace, names: tuple[str, ...], points: int = 101
                      ) -> dict[str, object]:
    """Estimate trajectories of both loops, sampled at `points` instants."""
    idx = np.unique(np.linspace(0, len(tr_f["t"]) - 1, points).round().astype(int))
    return {"t": [float(tr_f["t"][i]) for i in idx],
            "float": {n: [float(tr_f[n][i]) for i in idx] for n in names},
            "fixed": {n: [float(tr_x[n][i]) for i in idx] for n in names}}


def pe_text(pe: tuple[Tone, ...]) -> str:
    if not pe:
        return ""
    return ", p.e. " + " + ".join(f"{100 * t.amplitude:g} cm @ {t.hz:g} Hz" for t in pe)


def lost_increment_share(rec: dict[str, np.ndarray], params: ControllerParams,
                         dt: float, theta_frac: int) -> float:
    """Share of the adaptation, sum |dt gamma_i w_i s| over the run, carried by increments
    below half an LSB of a theta register with `theta_frac` fraction bits (those vanish
    when rounded); the worst of the three components."""
    p = params
    w = np.array([regressor(float(vi), p.v0, p.vc) for vi in rec["v"]]).T
    s = np.where(np.abs(rec["s"]) <= p.dead_zone, 0.0, rec["s"])
    inc = np.abs(np.asarray(p.gamma_diag)[:, None] * dt * w * s)
    lost = np.where(inc < 2.0 ** (-theta_frac - 1), inc, 0.0).sum(axis=1)
    return float(np.max(lost / np.maximum(inc.sum(axis=1), 1e-300)))


def word_length_sweep(task: str, pe: tuple[Tone, ...], duration: float,
                      params: ControllerParams | None = None,
                      plant: PlantParams | None = None, dt: float = 1e-3,
                      theta_fracs: tuple[int, ...] = (40, 32, 28, 24, 20, 16),
                      vel_fracs: tuple[int, ...] = (21, 18, 16, 14, 12, 10),
                      rms_float: float | None = None,
                      progress: Callable[[float], None] | None = None) -> dict[str, object]:
    """Fraction bits of theta_hat and of the velocity word, one at a time (the other at
    its default), each in closed loop with its float shadow.

    Reference envelope of a row: for theta, the default design's force budget; for the
    velocity, the budget of the 21-bit wire word itself (a float controller fed exact v
    vs the wire's v). `degrades_at` is the largest width whose shadow force difference
    leaves that envelope or whose tracking leaves the 5 % / 0.2 mm tolerance; every row
    also carries the budget predicted for its own width (it must hold: it is derived).
    """
    p = params or ControllerParams()
    pe = tuple(pe)
    if rms_float is None:
        rms_float = summarize(run_float(task, pe, duration, p, plant, dt)).rms_error_m
    fp = fixed_params(p, dt, pe)
    result: dict[str, object] = {"duration_s": duration, "rms_error_float_m": rms_float}
    n_runs, done = len(theta_fracs) + len(vel_fracs), 0
    for kind, widths in (("theta_frac", theta_fracs), ("vel_frac", vel_fracs)):
        rows = []
        for bits in widths:
            tf = bits if kind == "theta_frac" else FACC.frac_bits
            vf = bits if kind == "vel_frac" else FX.frac_bits
            tr, rec = run_fixed(task, pe, duration, p, plant, dt, theta_frac=tf, vel_frac=vf)
            dv = 2.0 ** (-vf - 1) + FX.lsb / 2.0 if vf < FX.frac_bits else 0.0
            envelope = error_budget(rec, fp, p, dt, pe,
                                    dv_in=FX.lsb / 2.0 if kind == "vel_frac" else 0.0)
            pred = error_budget(rec, fp, p, dt, pe, theta_frac=tf, dv_in=dv)
            du = np.abs(rec["u_fixed"] - rec["u_float"])
            dth = np.vstack([rec[f"{c}_fixed"] - rec[f"{c}_float"] for c in ("b", "a0", "a1")])
            rms = summarize(tr).rms_error_m
            row: dict[str, object] = {
                "bits": bits, "rms_error_m": rms, "tracking_ok": tracking_ok(rms, rms_float),
                "force_diff_max_lsb": float(np.max(du) / LSB_F),
                "force_diff_rms_lsb": float(np.sqrt(np.mean(du * du)) / LSB_F),
                "theta_diff_max": float(np.max(np.abs(dth))),
                "envelope_max_lsb": float(np.max(envelope["u"]) / LSB_F),
                "within_envelope": bool(np.all(du <= envelope["u"])),
                "predicted_budget_max_lsb": float(np.max(pred["u"]) / LSB_F),
                "within_predicted_budget": bool(np.all(du <= pred["u"])),
            }
            if kind == "theta_frac":
                row["lost_increment_share"] = lost_increment_share(rec, p, dt, bits)
            rows.append(row)
            done += 1
            if progress is not None:
                progress(done / n_runs)
        bad = [r["bits"] for r in rows if not (r["within_envelope"] and r["tracking_ok"])]
        result[kind] = {"rows": rows, "degrades_at": max(bad) if bad else None}  # type: ignore[type-var]
    return result


# --------------------------------------------------------------------------- plot


def plot_compare(tr_f: Trace, tr_x: Trace, rec: dict[str, np.ndarray],
                 budget: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """compare.png: tracking errors, shadow force difference vs budget, estimates."""
    from controller.analysis.plots import new_figure, save_figure

    fig = new_figure(10.0, 10.0)
    ax_e, ax_u, ax_th = fig.subplots(3, 1, sharex=True)
    t = tr_f["t"]
    ax_e.plot(t, 100 * (tr_f["xd_nom"] - tr_f["x"]), lw=0.8, label="float")
    ax_e.plot(tr_x["t"], 100 * (tr_x["xd_nom"] - tr_x["x"]), lw=0.8, ls="--", label="fixed")
    ax_e.set_ylabel("error $x_d - x$ [cm]")
    ax_e.legend(loc="best", fontsize="small")
    du = (rec["u_fixed"] - rec["u_float"]) / LSB_F
    tx = tr_x["t"]
    ax_u.plot(tx, du, lw=0.5, color="tab:blue", label="fixed - float (same inputs)")
    ax_u.plot(tx, budget["u"] / LSB_F, lw=0.8, color="tab:red", label="budget")
    ax_u.plot(tx, -budget["u"] / LSB_F, lw=0.8, color="tab:red")
    ax_u.set_ylabel("force difference [LSB = 15.3 uN]")
    ax_u.legend(loc="best", fontsize="small")
    for name, color in (("b_hat", "tab:blue"), ("alpha0_hat", "tab:orange"),
                        ("alpha1_hat", "tab:green")):
        ax_th.plot(t, tr_f[name], color=color, lw=1.0, label=f"{name} float")
        ax_th.plot(tx, tr_x[name], color=color, lw=1.0, ls="--", label=f"{name} fixed")
    ax_th.set_ylabel("estimates")
    ax_th.set_xlabel("time [s]")
    ax_th.legend(loc="best", fontsize="x-small", ncol=3)
    for ax in (ax_e, ax_u, ax_th):
        ax.grid(True, alpha=0.3)
    return save_figure(fig, path, title)
