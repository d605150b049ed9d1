"""What `identify` writes: identify.md (a person reads it), identify.json
(strict JSON, every value with its unit and interval), identify.toml (the axis file's
[plant] and [controller.params], units and the run in comments), friction_table.csv (the
drive-native velocity-to-force table), record.csv (the raw data) and the pictures."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from controller.analysis.identify_design import Design
from controller.analysis.identify_fit import Estimate, Identification, StribeckFit
from controller.analysis.plots import new_figure, save_figure
from controller.law.experiments import Plan
from controller.runtime.records import atomic_write_text, write_csv, write_json
from plant_emulator.plant.params import PlantParams

FILES = ("identify.md", "identify.json", "identify.toml", "friction_table.csv", "record.csv",
         "stribeck.png", "breakaway.png", "mass.png", "residuals.png")
TABLE_POINTS = 16
#: Parameters the report compares against the truth, with their units.
COMPARED = (("m", "kg"), ("alpha0", "N"), ("alpha1", "N"), ("v0", "m/s"), ("b", "N s/m"),
            ("sigma0", "N/m"), ("sigma1", "N s/m"), ("vc", "m/s"))
PARAM_UNITS = {"kp": "N/m", "kd": "N s/m", "ki": "N/(m s)", "mass": "kg", "b_hat": "N s/m",
               "alpha0_hat": "N", "alpha1_hat": "N", "v0": "m/s", "vc": "m/s",
               "sigma0_hat": "N/m", "sigma1_hat": "N s/m", "gamma": None}


def estimates(r: Identification) -> dict[str, Estimate | None]:
    st = r.stribeck
    return {"m": r.mass, "alpha0": st.alpha0 if st else None,
            "alpha1": st.alpha1 if st else None, "v0": st.v0 if st else None,
            "b": st.b if st else None, "sigma0": r.sigma0, "sigma1": r.sigma1, "vc": r.vc}


def friction_table(fit: StribeckFit, v_lo: float, v_hi: float, n: int = TABLE_POINTS
                   ) -> list[tuple[float, float]]:
    """(velocity [m/s], force [N]) for a drive's table with linear interpolation: 0, then
    n - 1 log-spaced speeds from v_lo to v_hi, and their negatives (odd symmetric)."""
    speeds = np.geomspace(v_lo, v_hi, n - 1)
    pos = [(float(v), float(fit.force(np.array([v]))[0])) for v in speeds]
    return [(-v, -f) for v, f in reversed(pos)] + [(0.0, 0.0)] + pos


def table_error(fit: StribeckFit, table: list[tuple[float, float]]) -> float:
    """The largest |interpolated - fitted| over the table's positive span [N]."""
    vs = np.array([v for v, _ in table if v > 0])
    fs = np.array([f for v, f in table if v > 0])
    grid = np.geomspace(vs[0], vs[-1], 2000)
    return float(np.max(np.abs(np.interp(grid, vs, fs) - fit.force(grid))))


def _fmt(e: Estimate | None) -> str:
    if e is None:
        return "not identified"
    return f"{e.value:.5g} {e.unit} [{e.low:.4g}, {e.high:.4g}]"


def _json_est(e: Estimate | None) -> dict[str, object] | None:
    return None if e is None else {"value": e.value, "ci95": [e.low, e.high], "unit": e.unit}


def axis_fragment(r: Identification, d: Design | None, run: str) -> str:
    """The axis file's [plant] and [controller.params] as identified (TOML)."""
    lines = [f"# identified by: {run}", "[plant]  # the axis as identified (friction-hil hil "
             "--set plant.NAME=VALUE emulates it)"]
    units = {"m": "kg", "alpha0": "N", "alpha1": "N", "v0": "m/s", "b": "N s/m",
             "sigma0": "N/m", "sigma1": "N s/m", "vc": "m/s"}
    for name, e in estimates(r).items():
        if e is not None:
            lines.append(f'{name} = "{e.value:.6g} {units[name]}"  # 95 % [{e.low:.4g}, '
                         f"{e.high:.4g}], {_source(name)}")
    if r.shape:
        lines.append(f'stribeck = "{r.shape}"  # the shape with the lower residual')
    if d is not None:
        lines += ["", "[controller.params]  # designed for the identified axis"]
        for name, value in d.params.items():
            unit = PARAM_UNITS[name]
            text = f'"{value:.6g} {unit}"' if unit else f"{value:.6g}"
            lines.append(f"{name} = {text}  # {_design_source(name)}")
        lines += ["", "# p.e. for [controller] pe (section 4.6 level, thesis tone scaled):",
                  f'# pe = [{{ amplitude = "{d.pe.amplitude * 100:g} cm", frequency = '
                  f'"{d.pe.hz:g} Hz" }}]']
    return "\n".join(lines) + "\n"


def _source(name: str) -> str:
    return {"m": "mass sines", "sigma0": "pre-sliding sines", "sigma1": "pre-sliding sines",
            "vc": "pre-sliding sines"}.get(name, "Stribeck velocity holds")


def _design_source(name: str) -> str:
    if name in ("kp", "kd", "ki"):
        return "thesis gain x identified m (same closed-loop poles)"
    if name == "mass":
        return "identified m: the acceleration feed-forward m xd''"
    if name == "gamma":
        return ("thesis Gamma = 10 x identified m x kappa (breakaway alpha0 + alpha1 over "
                "the thesis' 1.5 N)")
    return "identified"


def write_report(out: Path, plan: Plan, r: Identification, d: Design | None,
                 cols: dict[str, np.ndarray], u_applied: np.ndarray, run: str,
                 truth: PlantParams | None = None, status: str = "ok") -> dict[str, Path]:
    """Every file of FILES into `out` (atomically); returns them by name."""
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    names = [c for c in ("t", "x_meas", "v_meas", "u", "segment", "v_ref") if c in cols]
    n = len(cols["t"])
    rows = zip(*(np.asarray(cols[c])[:n].tolist() for c in names), u_applied[:n].tolist(),
               strict=True)
    paths["record.csv"] = write_csv(out / "record.csv", [*names, "u_applied"], rows,
                                    float_format=lambda v: f"{v:.10g}")
    st = r.stribeck
    table: list[tuple[float, float]] = []
    if st is not None:
        speeds = [p.speed for p in r.points if p.steady]
        table = friction_table(st, min(speeds), max(speeds))
        paths["friction_table.csv"] = write_csv(out / "friction_table.csv",
                                                ["velocity_m_per_s", "force_n"], table,
                                                float_format=lambda v: f"{v:.6g}")
    est = estimates(r)
    doc: dict[str, object] = {
        "status": status, "run": run, "problems": r.problems, "shape": r.shape,
        "parameters": {k: _json_est(v) for k, v in est.items()},
        "truth": ({k: getattr(truth, k) for k, _ in COMPARED} if truth else None),
        "breakaway_n": {("+" if k > 0 else "-"): v for k, v in r.breakaway.items()},
        "asymmetry": r.asymmetry(),
        "stribeck_fits": {s: {"alpha0": _json_est(f.alpha0), "alpha1": _json_est(f.alpha1),
                              "v0": _json_est(f.v0), "b": _json_est(f.b),
                              "rms_residual_n": f.rms_residual, "points": f.n_points}
                          for s, f in r.fits.items()},
        "stribeck_points": [asdict(p) for p in r.points],
        "mass_rms_residual_n_s": r.mass_rms_residual,
        "presliding": [asdict(t) for t in r.presliding],
        "design": (None if d is None else {
            "params": {k: {"value": v, "unit": PARAM_UNITS[k]} for k, v in d.params.items()},
            "pe": {"amplitude_m": d.pe.amplitude, "hz": d.pe.hz, "level": d.pe_level,
                   "level_thesis": d.pe_level_thesis},
            "section_4_6": d.section_4_6}),
        "friction_table": {"unit": ["m/s", "N"], "points": table,
                           "max_interpolation_error_n": table_error(st, table) if table
                           else None},
        "plan": {"duration_s": plan.duration, "rate_hz": 1 / plan.dt,
                 "moves": [seg.describe(plan.dt) for seg in plan.segments]},
    }
    paths["identify.json"] = write_json(out / "identify.json", doc)
    paths["identify.toml"] = atomic_write_text(out / "identify.toml", axis_fragment(r, d, run))
    paths.update(_plots(out, plan, r, cols, u_applied))
    paths["identify.md"] = atomic_write_text(out / "identify.md",
                                             _markdown(plan, r, d, run, truth, table, status))
    return paths


def _markdown(plan: Plan, r: Identification, d: Design | None, run: str,
              truth: PlantParams | None, table: list[tuple[float, float]], status: str) -> str:
    lines = [f"# Axis identification ({status})", "", f"Run: `{run}`", "",
             f"Plan: {len(plan.segments)} moves, {plan.duration:.2f} s at {1 / plan.dt:g} Hz "
             f"(`identify --dry-run` lists them).", ""]
    if r.problems:
        lines += ["## Problems", ""] + [f"- {p}" for p in r.problems] + [""]
    lines += ["## Parameters (eq. 2.4), 95 % intervals", "",
              "| parameter | identified | true | error |", "|---|---|---|---|"]
    for name, e in estimates(r).items():
        true = getattr(truth, name) if truth else None
        err = (f"{100 * (e.value / true - 1):+.2f} %" if e is not None and true else "")
        lines.append(f"| {name} | {_fmt(e)} | {'' if true is None else f'{true:.5g}'} | "
                     f"{err} |")
    lines += ["", f"Stribeck shape: **{r.shape}** (rms residual: " + ", ".join(
        f"{s} {f.rms_residual * 1e3:.3g} mN" for s, f in r.fits.items()) + ").", ""]
    if r.breakaway:
        lines.append("Breakaway (slow ramp): " + ", ".join(
            f"{'+' if k > 0 else '-'} {v:.4g} N" for k, v in sorted(r.breakaway.items())))
    asym = r.asymmetry()
    if asym:
        lines.append("Asymmetry (+ minus -, of the mean): " + ", ".join(
            f"{k} {100 * v:+.2f} %" for k, v in asym.items()))
    if d is not None:
        lines += ["", "## Designed loop", "", "| parameter | value | unit |", "|---|---|---|"]
        lines += [f"| {k} | {v:.6g} | {PARAM_UNITS[k] or ''} |" for k, v in d.params.items()]
        lines += ["", f"p.e.: {d.pe.amplitude * 100:g} cm at {d.pe.hz:g} Hz (p.e. level "
                  f"{d.pe_level:.3g}, the thesis' 1 cm at 2 Hz on its plant: "
                  f"{d.pe_level_thesis:.3g}); section 4.6 bounds: "
                  + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                              for k, v in d.section_4_6.items())]
    if table:
        lines += ["", f"Velocity-to-force table: {len(table)} points in friction_table.csv "
                  "(linear interpolation)."]
    lines += ["", "![Stribeck](stribeck.png)", "![breakaway](breakaway.png)",
              "![mass](mass.png)", "![residuals](residuals.png)", "",
              "Axis file fragment (identify.toml):", "", "```toml",
              axis_fragment(r, d, run).rstrip(), "```", ""]
    return "\n".join(lines)


def _plots(out: Path, plan: Plan, r: Identification, cols: dict[str, np.ndarray],
           u_applied: np.ndarray) -> dict[str, Path]:
    paths = {}
    t = np.asarray(cols["t"])
    n = len(t)
    fig = new_figure(7, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    for d, mk in ((1, "o"), (-1, "s")):
        pts = [p for p in r.points if p.direction == d and p.speed > 0]
        ax.plot([p.speed for p in pts], [p.force for p in pts], mk, mfc="none",
                    label=f"measured {'+' if d > 0 else '-'}")
    if r.stribeck is not None:
        vs = np.geomspace(min(p.speed for p in r.points), max(p.speed for p in r.points), 300)
        for s, f in r.fits.items():
            y = f.force(vs)
            ax.plot(vs, y, "-" if s == r.shape else ":", label=f"fit {s}")
            if s == r.shape:
                band = 1.96 * f.rms_residual
                ax.fill_between(vs, y - band, y + band, alpha=0.3,
                                label="95 % band (residual)")
    ax.set_xlabel("|v| [m/s]")
    ax.set_ylabel("steady |force| [N]")
    if any(p.speed > 0 for p in r.points):
        ax.set_xscale("log")
        ax.legend()
    paths["stribeck.png"] = save_figure(fig, out / "stribeck.png", "Stribeck curve")
    fig = new_figure(7, 4.5)
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    for seg in plan.segments:
        if seg.kind == "ramp" and seg.start < n:
            sl = slice(seg.start, min(seg.end, n))
            tt = t[sl] - t[seg.start]
            ax1.plot(tt, u_applied[sl], label=f"force {'+' if seg.direction > 0 else '-'}")
            ax2.plot(tt, 1e3 * (cols["x_meas"][sl] - cols["x_meas"][seg.start]))
    ax1.set_ylabel("force [N]")
    ax1.legend()
    ax2.set_ylabel("x - x0 [mm]")
    ax2.set_xlabel("time in ramp [s]")
    paths["breakaway.png"] = save_figure(fig, out / "breakaway.png", "Breakaway ramps")
    fig = new_figure(7, 4.5)
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2)
    st = r.stribeck
    for seg in plan.segments:
        if seg.kind == "mass" and seg.start < n:
            sl = slice(seg.start, min(seg.end, n))
            ax1.plot(t[sl], cols["v_meas"][sl], label=f"v {'+' if seg.direction > 0 else '-'}")
            if st is not None and r.mass is not None:
                v = cols["v_meas"][sl]
                a = np.gradient(v, plan.dt)
                ax2.plot(t[sl], u_applied[sl] - np.sign(v) * st.force(v), label="u - F_ss(v)")
                ax2.plot(t[sl], r.mass.value * a, ":", label="m dv/dt")
    ax1.set_ylabel("v [m/s]")
    ax2.set_ylabel("force [N]")
    ax2.set_xlabel("t [s]")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=7)
    paths["mass.png"] = save_figure(fig, out / "mass.png", "Mass fit")
    fig = new_figure(7, 3.5)
    ax = fig.add_subplot(1, 1, 1)
    if st is not None:
        v = np.asarray(cols["v_meas"])
        fast = np.abs(v) > 3 * st.v0.value
        model = np.where(fast, np.sign(v) * st.force(v), np.nan)
        ax.plot(t, np.where(fast, u_applied[:n] - model, np.nan), lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u - F_ss(v) [N]")
    paths["residuals.png"] = save_figure(fig, out / "residuals.png",
                                         "Residual over time (|v| > 3 v0; inertia included)")
    return paths
