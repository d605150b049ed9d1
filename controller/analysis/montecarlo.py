"""Monte-Carlo robustness studies (chapter 5.3 and beyond): one scenario, some of its plant
and controller parameters drawn from distributions, thousands of samples.

Every sample is drawn up front from one numpy Generator seeded by the study's seed
(parameter after parameter, in the order given), then the samples run through
`controller.bench.batch.run_batch` (batched, in chunks, locally or on a Dask cluster);
a sample's figures do not depend on the chunk it ran in, so a seed gives the same study
on any number of workers. Each sample is also a plain ``friction-hil simulate`` command
(`simulate_command`), which reproduces its figures one by one.

Distributions (``--vary SCOPE.NAME=DIST:ARGS``): ``normal:MEAN:SD``, ``uniform:LOW:HIGH``,
``lognormal:MEDIAN:SIGMA`` (MEDIAN exp(SIGMA N(0, 1)), so SIGMA is the spread of the
logarithm) and ``choice:A:B:...`` (one of the values, equally likely; any field type).
"""

from __future__ import annotations

import dataclasses
import math
import shlex
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.analysis.plots import new_figure, save_figure
from controller.bench.batch import run_batch
from controller.bench.batched_loop import BatchResult
from controller.bench.chunks import DEFAULT_CHUNK
from controller.bench.metrics import ESTIMATES
from controller.bench.scenario import Scenario
from controller.law.params import ControllerParams
from controller.runtime.overrides import field_types, parse_value
from controller.runtime.records import write_csv, write_json
from plant_emulator.plant.params import PlantParams

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from controller.bench.cluster import Cluster

SCOPES: dict[str, type] = {"plant": PlantParams, "controller": ControllerParams}
DISTRIBUTIONS = {"normal": "normal:MEAN:SD", "uniform": "uniform:LOW:HIGH",
                 "lognormal": "lognormal:MEDIAN:SIGMA", "choice": "choice:A:B:..."}
#: A sample's figures: `summarize`'s (second half) and the estimate drift.
FIGURES = ("max_abs_error_m", "rms_error_m", "stick_fraction", "max_abs_force_n",
           "peak_force_n", "rms_error_cmd_m", "estimate_drift")
#: The figures whose distributions are plotted, with their axis labels and scales.
PLOTTED = (("rms_error_m", "rms error to the nominal trajectory [cm]", 100.0),
           ("stick_fraction", "stick fraction (|v| < vc), 2nd half", 1.0),
           ("estimate_drift", "estimate drift, 2nd half", 1.0))
PERCENTILES = (0, 1, 5, 25, 50, 75, 95, 99, 100)
OUTPUT_FILES = ("samples.csv", "distributions.png", "summary.json")


class StudyError(ValueError):
    """A bad study definition (a --vary item, a sample a parameter's checks refuse)."""


@dataclass(frozen=True)
class Vary:
    """One varied parameter: SCOPE.NAME drawn from DIST with its arguments."""

    scope: str
    name: str
    dist: str
    args: tuple[Any, ...]
    text: str

    @property
    def key(self) -> str:
        return f"{self.scope}.{self.name}"

    def draw(self, rng: np.random.Generator, n: int) -> list[Any]:
        """n values (Python scalars) from `rng`."""
        if self.dist == "normal":
            return [float(v) for v in rng.normal(self.args[0], self.args[1], n)]
        if self.dist == "uniform":
            return [float(v) for v in rng.uniform(self.args[0], self.args[1], n)]
        if self.dist == "lognormal":
            return [float(self.args[0] * math.exp(self.args[1] * z))
                    for z in rng.standard_normal(n)]
        picks = rng.integers(0, len(self.args), n)
        return [self.args[int(i)] for i in picks]


def parse_vary(text: str) -> Vary:
    """``SCOPE.NAME=DIST:ARG:ARG`` into a `Vary`; raises StudyError naming the problem."""
    key, sep, spec = text.partition("=")
    scope, dot, name = key.strip().partition(".")
    if not sep or not dot or not name:
        raise StudyError(f"--vary {text!r} is not SCOPE.NAME=DIST:ARGS "
                         "(e.g. plant.v0=normal:1e-3:1e-4)")
    if scope not in SCOPES:
        raise StudyError(f"--vary {text!r}: unknown scope {scope!r}; expected plant or "
                         "controller")
    types = field_types(SCOPES[scope])
    if name not in types:
        raise StudyError(f"--vary {text!r}: unknown {scope} parameter {name!r}; valid: "
                         f"{', '.join(types)}")
    dist, *raw = spec.strip().split(":")
    if dist not in DISTRIBUTIONS:
        raise StudyError(f"--vary {text!r}: unknown distribution {dist!r}; known: "
                         f"{', '.join(DISTRIBUTIONS.values())}")
    if dist == "choice":
        if not raw or any(not r for r in raw):
            raise StudyError(f"--vary {text!r}: choice needs values, choice:A:B:...")
        try:
            values = tuple(parse_value(types[name], r) for r in raw)
        except ValueError as exc:
            raise StudyError(f"--vary {text!r}: {exc}") from None
        return Vary(scope, name, dist, values, text)
    if types[name] is not float:
        raise StudyError(f"--vary {text!r}: {scope}.{name} is not a number; use choice:A:B")
    if len(raw) != 2:
        raise StudyError(f"--vary {text!r}: {dist} takes two numbers, "
                         f"{DISTRIBUTIONS[dist]}")
    try:
        a, b = (float(r) for r in raw)
    except ValueError:
        raise StudyError(f"--vary {text!r}: {DISTRIBUTIONS[dist]} needs numbers") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise StudyError(f"--vary {text!r}: the arguments must be finite")
    if dist == "normal" and b < 0:
        raise StudyError(f"--vary {text!r}: the standard deviation must be >= 0")
    if dist == "uniform" and a > b:
        raise StudyError(f"--vary {text!r}: uniform needs LOW <= HIGH")
    if dist == "lognormal" and (a <= 0 or b < 0):
        raise StudyError(f"--vary {text!r}: lognormal needs MEDIAN > 0 and SIGMA >= 0")
    return Vary(scope, name, dist, (a, b), text)


def check_varies(varies: Sequence[Vary]) -> None:
    """At least one, and each parameter once."""
    if not varies:
        raise StudyError("give at least one --vary SCOPE.NAME=DIST:ARGS")
    seen: set[str] = set()
    for v in varies:
        if v.key in seen:
            raise StudyError(f"--vary: {v.key} is varied twice")
        seen.add(v.key)


def draw_samples(varies: Sequence[Vary], samples: int, seed: int) -> list[dict[str, Any]]:
    """Every sample's drawn values ({"plant.v0": ..., ...}), from one Generator(seed)."""
    if samples < 1:
        raise StudyError(f"--samples must be >= 1, got {samples}")
    rng = np.random.default_rng(seed)
    columns = {v.key: v.draw(rng, samples) for v in varies}
    return [{k: col[i] for k, col in columns.items()} for i in range(samples)]


def sample_scenarios(base: Scenario, draws: Sequence[dict[str, Any]]) -> list[Scenario]:
    """The base scenario with each sample's values; a value a parameter's own checks
    refuse is a StudyError naming the sample (before anything runs)."""
    out = []
    for i, values in enumerate(draws):
        changes: dict[str, dict[str, Any]] = {"plant": {}, "controller": {}}
        for key, value in values.items():
            scope, name = key.split(".", 1)
            changes[scope][name] = value
        try:
            out.append(dataclasses.replace(
                base, plant=dataclasses.replace(base.plant, **changes["plant"]),
                params=dataclasses.replace(base.params, **changes["controller"]),
                overrides={**base.overrides, **values}))
        except ValueError as exc:
            shown = ", ".join(f"{k}={v!r}" for k, v in values.items())
            raise StudyError(f"sample {i} ({shown}): {exc}; narrow the distribution") \
                from None
    return out


def _arg(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def simulate_command(base: Scenario, values: dict[str, Any]) -> str:
    """The ``friction-hil simulate`` command that runs one sample one by one (``--json``
    prints its figures)."""
    words = ["friction-hil", "simulate", "--task", base.task, "--controller",
             base.controller, "--duration", repr(base.duration), "--rate",
             repr(base.rate_hz)]
    for tone in base.pe:
        text = f"{tone.amplitude!r}@{tone.hz!r}"
        words += ["--pe", text + (f"@{tone.phase!r}" if tone.phase else "")]
    if base.variant != "nominal":
        words += ["--variant", base.variant]
    if base.arith != "float":
        words += ["--arith", base.arith]
    for key, value in {**base.overrides, **values}.items():
        words += ["--set", f"{key}={_arg(value)}"]
    return shlex.join([*words, "--json"])


@dataclass
class Study:
    """A finished study: its definition, every sample's values and results."""

    base: Scenario
    varies: list[Vary]
    samples: int
    seed: int
    draws: list[dict[str, Any]]
    results: list[BatchResult]
    wall_time_s: float = 0.0
    where: str = "local"
    rows: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.rows = [self._row(i) for i in range(len(self.draws))]

    def _row(self, i: int) -> dict[str, Any]:
        r = self.results[i]
        row: dict[str, Any] = {"sample": i, **self.draws[i]}
        m = r.summary.metrics if r.summary is not None else None
        for name in FIGURES:
            if name == "estimate_drift":
                row[name] = r.estimate_drift
            else:
                row[name] = getattr(m, name) if m is not None else float("nan")
        for name in ESTIMATES:
            row[f"{name}_final"] = r.final_estimates.get(name, float("nan"))
        row["status"] = "ok" if not r.error else r.error
        row["command"] = simulate_command(self.base, self.draws[i])
        return row

    @property
    def columns(self) -> list[str]:
        return list(self.rows[0])

    def values(self, name: str) -> np.ndarray:
        """A figure over the samples that ran (failed ones left out)."""
        return np.array([r[name] for r in self.rows if r["status"] == "ok"], dtype=float)

    def percentiles(self) -> dict[str, dict[str, float]]:
        out = {}
        for name in FIGURES:
            v = self.values(name)
            if len(v) == 0:
                continue
            stats = {f"p{p}": float(x) for p, x in zip(PERCENTILES, np.percentile(
                v, PERCENTILES), strict=True)}
            stats.update(mean=float(np.mean(v)), std=float(np.std(v)))
            out[name] = stats
        return out

    def worst(self, k: int = 5) -> dict[str, list[dict[str, Any]]]:
        """The k samples with the largest value of each plotted figure (and the max
        error), each with its drawn values, figures and re-run command."""
        ok = [r for r in self.rows if r["status"] == "ok"]
        out = {}
        for name in ("rms_error_m", "max_abs_error_m", "stick_fraction", "estimate_drift"):
            ranked = sorted(ok, key=lambda r, n=name: (-r[n], r["sample"]))[:k]
            out[name] = [{c: r[c] for c in ("sample", *self.draws[0], *FIGURES, "command")}
                         for r in ranked]
        return out

    def summary(self, k: int = 5) -> dict[str, Any]:
        b = self.base
        failed = [{"sample": r["sample"], "error": r["status"], "command": r["command"]}
                  for r in self.rows if r["status"] != "ok"]
        return {
            "study": {"task": b.task, "controller": b.controller, "variant": b.variant,
                      "arith": b.arith, "duration_s": b.duration, "rate_hz": b.rate_hz,
                      "pe": b.pe, "overrides": b.overrides, "samples": self.samples,
                      "seed": self.seed, "vary": [v.text for v in self.varies],
                      "sampling": "one numpy Generator(seed), parameters in --vary order"},
            "samples_ok": self.samples - len(failed),
            "failed": failed,
            "figures": "second half of each run; estimate drift = |theta_hat(T) - "
                       "theta_hat(T/2)| / |theta_hat(T/2)|",
            "percentiles": self.percentiles(),
            "worst": self.worst(k),
            "wall_time_s": self.wall_time_s,
            "ran_on": self.where,
        }


def run_study(base: Scenario, varies: Sequence[Vary], samples: int, seed: int,
              workers: int | None = None, chunk_size: int = DEFAULT_CHUNK,
              cluster: Cluster | None = None,
              progress: Callable[[float], None] | None = None,
              scenarios: list[Scenario] | None = None) -> Study:
    """Draw the samples (unless `scenarios` are given, drawn already) and run them."""
    import time

    check_varies(varies)
    draws = draw_samples(varies, samples, seed)
    items = scenarios if scenarios is not None else sample_scenarios(base, draws)
    start = time.perf_counter()
    results = run_batch(items, workers, progress, chunk_size=chunk_size, cluster=cluster,
                        strict=False)
    where = "local" if cluster is None else f"dask ({cluster.n_workers} worker threads)"
    return Study(base, list(varies), samples, seed, draws, results,
                 time.perf_counter() - start, where)


def write_study(study: Study, out_dir: str | Path, worst: int = 5) -> dict[str, Path]:
    """samples.csv, distributions.png and summary.json into `out_dir`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / name for name in OUTPUT_FILES}
    cols = study.columns
    write_csv(paths["samples.csv"], cols, ([r[c] for c in cols] for r in study.rows))
    save_figure(distribution_figure(study), paths["distributions.png"], _title(study))
    write_json(paths["summary.json"], study.summary(worst))
    return paths


def _title(study: Study) -> str:
    b = study.base
    pe = " + ".join(f"{100 * t.amplitude:g} cm @ {t.hz:g} Hz" for t in b.pe) or "no p.e."
    return (f"{b.controller}, task {b.task}, {pe}, plant {b.variant}, {b.duration:g} s\n"
            f"{study.samples} samples (seed {study.seed}): " + ", ".join(
                v.text for v in study.varies))


def distribution_figure(study: Study) -> Figure:
    """Histogram and empirical CDF of the rms error, stick fraction and estimate drift,
    with the median and the 95th percentile marked."""
    fig = new_figure(11.0, 10.0)  # requires the [plot] extra: matplotlib is there
    from matplotlib.ticker import MaxNLocator

    for row, (name, label, scale) in enumerate(PLOTTED):
        v = np.sort(study.values(name)) * scale
        hist = fig.add_subplot(len(PLOTTED), 2, 2 * row + 1)
        cdf = fig.add_subplot(len(PLOTTED), 2, 2 * row + 2)
        if len(v):
            hist.hist(v, bins=min(50, max(10, len(v) // 20)), color="tab:blue")
            cdf.step(v, np.arange(1, len(v) + 1) / len(v), where="post", color="tab:blue")
            for p, style in ((50, "--"), (95, ":")):
                x = float(np.percentile(v, p))
                for ax in (hist, cdf):
                    ax.axvline(x, color="tab:red", linestyle=style, label=f"p{p} {x:.7g}")
        # left, so the axis' offset text (e.g. 1e-5+5.3526, right) never overlaps it
        hist.set_xlabel(label, loc="left")
        hist.set_ylabel("samples")
        cdf.set_xlabel(label, loc="left")
        cdf.set_ylabel("share of samples <= x")
        cdf.set_ylim(0.0, 1.0)
        for ax in (hist, cdf):
            ax.xaxis.set_major_locator(MaxNLocator(6))
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
    failed = study.samples - len(study.values("rms_error_m"))
    if failed:
        fig.text(0.5, 0.005, f"{failed} sample(s) failed (plant diverged): left out",
                 ha="center", fontsize="small")
    return fig
