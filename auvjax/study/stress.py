"""Stress studies: how much of one adversity each law tolerates (``auvjax study comm`` and
``auvjax study actuators``).

Contract::

    load_stress(path, kind) -> StressStudy        # read and check a stress-study file; nothing runs
    stress_from_dict(data, kind, path, text)      # the same from a parsed dict
    analyse_stress(study, out_dir) -> StressAnalysis   # the numbers, from the store; runs nothing

A stress study is a set of *stresses* (``[stress.NAME]``), each a sweep of one scenario key
(a link delay, a loss probability, an event-trigger threshold, a thrust limit) over
``controllers x [vary] x values x seeds``, every cell over the same ``seeds`` disturbance
realisations (the sweep engine's ``common_disturbance``: replicate ``j`` uses
``run_key(seed, j)`` in every cell, so laws, variants and stress levels are paired). The
runs go through the sweep engine and its store (:func:`auvjax.study.runner.run_study`:
resumable, locked, atomic).

What is measured, per controller (and per value of the optional ``vary`` axis, such as
anti-windup off/on):

- **containment** of a run: ``metric < threshold`` (default ``e_tail_max < 0.1 m``; a run
  that diverged does not contain); the contained fraction of a stress level over its seeds;
- **margin**: walking from the least stressed level (the smallest value for ``margin =
  "largest"``, the largest for ``"smallest"``), the last level at which the contained fraction
  is at least ``fraction`` (0.95) with every less stressed level contained too. It is a grid
  value; ``"< v0"`` when the least stressed level already fails, ``">= v_last"`` when none
  fails (censored). Its CI is the percentile interval of the margin over ``n_boot`` bootstrap
  resamples of the seeds (the same resample for every level, law and variant: the seeds are
  shared). Two margins are compared on those same resamples: the share of resamples in which
  one law's margin is larger, equal, smaller;
- **per level**: the contained fraction with its exact (Clopper-Pearson) interval, the 95 %
  quantile and the median of every report metric with BCa CIs (:mod:`auvjax.study.stats`);
  a metric given per axis (``tau_cmd_peak``: surge, sway, yaw) is taken at its largest axis;
- **degradation** of a law at a level: the per-seed ratio ``metric(level) / metric(least
  stressed level)``, its geometric mean with a CI over the seeds finite at both levels (the
  diverged ones are counted apart); laws are compared by the paired ratio of their
  degradations, and directly by the paired ratio of the metric at every level (a level where
  fewer than 2 seeds are finite under both has no comparison). "Degrades least" is only said
  among the lines that contain at the least stressed level, within one variant;
- **Pareto front** (``pareto = "msg_rate"``): the mean of the ``pareto`` metric against the
  95 % quantile of ``metric`` at every (law, level), and the points no other point beats in both;
- **variants** (``vary``): per law and level, the paired ratio of the metric with each variant
  against the first, and the margins compared (what anti-windup buys).

A **laws** study (``study = "laws"``; :mod:`auvjax.study.laws`) reads the same file: its
stresses sweep what the comparison of the laws may depend on (the initial-offset scale,
``Gamma``, ``k1``, the predictor start, a delay, thrust limits); it reports paired ratios of
the report metrics (by default every window metric of :mod:`auvjax.transient`, which its
``[set]`` must switch on with ``time.transient_deltas``) and the crossover time, not margins
(``[contain]`` is not used).

File keys::

    kind = "study"; study = "comm" | "actuators" | "laws"   # the command that runs it
    name, description
    scenario = "paper"; [set]                          # overrides for every stress
    duration, dt, seed = 0, seeds = 100, x64 = false, integrator = "rk4"
    controllers = [{ law = "pndsc", feedback = "state" }, ...]   # default: PNDSC, NDSC, output PNDSC
    [contain] metric = "e_tail_max"; threshold = 0.1; fraction = 0.95
    [report] metrics = ["e_tail_max", "settle_time", ...]        # summarised per level
    [stats] n_boot = 2000; level = 0.95
    [stress.NAME]
    title = "uniform link delay"; axis = "comm.delay_steps"
    values = [0, 50, 100]              # or a sweep axis table: { values = [...], relative = true }
    margin = "largest" | "smallest"    # which end is the stressed one
    scale = 1.0; unit = "steps"        # how levels are shown: value x scale, in unit
                                       # (scale = "dt": levels are steps, shown in s, or ms with unit = "ms")
    [stress.NAME.set]                  # overrides for this stress only
    [stress.NAME.vary] "gains.anti_windup.on" = [0, 1]     # at most one vary axis
    pareto = "msg_rate"                # optional: a Pareto front of this metric against metric
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from . import stats
from .config import DEFAULT_COMPARE
from .kind import RUN_KEYS, SCENARIO_KEYS, TABLE_KEYS, CheckedStudy, StudyError, StudyFile
from .paths import STORE

#: The study kinds this module runs, with what each is about (``auvjax study KIND``).
KINDS = {
    "comm": "delay margin, loss tolerance, event-trigger Pareto front per law (docs/model.md §15)",
    "actuators": "smallest thrust limit that contains, time to containment, what anti-windup buys (docs/model.md §16)",
    "laws": "PNDSC against NDSC over random initial states: paired ratios of the transient metrics, crossover time",
}
#: The laws study's default controllers: the reference (PNDSC) first.
LAWS_CONTROLLERS = ({"law": "pndsc", "feedback": "state"}, {"law": "ndsc", "feedback": "state"})
TOP_KEYS = ("study", *SCENARIO_KEYS, *RUN_KEYS, *TABLE_KEYS, "stress")
#: Keys that change the analysis only, not the runs (left out of the study's identity).
ANALYSIS_KEYS = ("contain", "report", "stats")
STRESS_KEYS = ("title", "axis", "values", "margin", "scale", "unit", "set", "vary", "pareto")
REPORT_METRICS = ("e_tail_max", "settle_time", "hull_dist_tail_max")


@dataclasses.dataclass(frozen=True)
class Stress:
    """One ``[stress.NAME]`` table, checked."""

    name: str
    title: str
    axis: str
    largest: bool
    scale: float
    unit: str
    vary: str | None
    pareto: str | None
    settings: str = "{}"


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class StressStudy(CheckedStudy):
    """A checked stress study (module docstring). ``sweeps`` maps a stress name to its sweep dict.

    Its identity leaves out the analysis keys (``contain``, ``report``, ``stats``) and the
    stresses' display keys, so changing them only needs ``--report-only``."""

    metric: str
    threshold: float
    fraction: float
    report_metrics: tuple[str, ...]
    n_boot: int
    level: float
    stresses: Mapping[str, Stress]
    analysis_keys = ANALYSIS_KEYS
    display_keys: ClassVar[Mapping[str, tuple[str, ...]]] = {"stress": ("title", "scale", "unit", "margin", "pareto")}


def load_stress(path: str | Path, kind: str) -> StressStudy:
    """Read and check the stress-study file at ``path`` for ``auvjax study KIND``."""
    from .kind import read_file

    text, data = read_file(path)
    return stress_from_dict(data, kind, path=str(path), text=text)


def _dt_of(f: StudyFile, common: Mapping[str, Any]) -> float:
    """The study's step (its ``dt``, else its scenario's) for ``scale = "dt"``."""
    if "dt" in common:
        return float(common["dt"])
    return f.run_spec({**common, "set": f.data.get("set", {}), "law": "pndsc", "feedback": "state"}).dt


def _merge(*tables: Mapping[str, Any]) -> dict[str, Any]:
    """Nested tables merged, later ones winning key by key."""
    out: dict[str, Any] = {}
    for table in tables:
        for k, v in table.items():
            out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def refuse_declared(data: Mapping[str, Any], command: str, path: str | None, text: str | None, declared: Any) -> None:
    """Refuse a file whose ``study`` key names another kind than ``command``'s."""
    if declared != command:
        hint = f"`auvjax study {declared}`" if declared in KINDS else "the command its `study` key names"
        where = StudyFile(data, path, text)
        raise where.err("study", f"this is a {declared!r} study file, not a {command!r} one: run it with {hint}")


def file_kind(data: Mapping[str, Any], path: str | None, command: str) -> Any:
    """The stress kind a file declares (its ``study`` key; without it, ``command`` for a file
    that is not an ultimate-bound one); a file with ``[stress.*]`` tables must name a stress kind."""
    if "stress" in data and data.get("study", command) not in KINDS:
        raise StudyError(f"{path}: study = {data.get('study')!r}: unknown study kind; valid: {', '.join(KINDS)}")
    bound_file = "stress" not in data and "axes" in data  # an ultimate-bound file has [axes], a stress file [stress.*]
    return data.get("study", None if bound_file else command if command in KINDS else None)


def stress_from_dict(
    data: Mapping[str, Any], kind: str, path: str | None = None, text: str | None = None
) -> StressStudy:
    """Check a parsed stress-study file and build one sub-sweep per stress (module docstring)."""
    f = StudyFile(data, path, text)
    err = f.err
    refuse_declared(data, kind, path, text, data.get("study", kind))
    f.take_top(TOP_KEYS)
    data = f.data

    seeds = f.seeds(100, per="level")
    contain = f.table("contain", ("metric", "threshold", "fraction"))
    metric = contain.get("metric", "e_tail_max")
    if not isinstance(metric, str):
        raise err("contain.metric", f"metric must be a metric name, e.g. 'e_tail_max' (got {metric!r})")
    threshold = f.threshold(contain)
    fraction = contain.get("fraction", 0.95)
    if not isinstance(fraction, (int, float)) or isinstance(fraction, bool) or not 0 < fraction <= 1:
        raise err("contain.fraction", f"fraction must be a number in (0, 1] (got {fraction!r})")
    report = f.table("report", ("metrics",))
    metrics = report.get("metrics", [] if kind == "laws" else list(REPORT_METRICS))  # laws: from the windows
    if kind == "laws" and not metrics:
        metrics = ["nn_err_transient_max"]
    metrics = f.metrics("report.metrics", metrics)
    n_boot, level = f.stats()
    controllers = f.controllers(LAWS_CONTROLLERS if kind == "laws" else DEFAULT_COMPARE)
    stresses_in = data.get("stress")
    if not isinstance(stresses_in, dict) or not stresses_in:
        raise err("stress", "a stress study needs [stress.NAME] tables, e.g. [stress.delay] axis = 'comm.delay_steps'")

    common = f.horizon(("scenario", "duration", "dt", "seed", "x64", "integrator"))
    base_set = data.get("set", {})
    if not isinstance(base_set, dict):
        raise err("set", "set must be a table of scenario overrides, e.g. [set] comm.max_delay_steps = 500")
    name = f.name(kind)
    stresses: dict[str, Stress] = {}
    sweeps: dict[str, dict[str, Any]] = {}
    for part, spec in stresses_in.items():
        key = f"stress.{part}"
        spec = f.table(key, STRESS_KEYS, spec)
        axis = spec.get("axis")
        if not isinstance(axis, str) or "values" not in spec:
            raise err(key, f"[{key}] needs axis = 'SCENARIO.KEY' and values = [...] (the stress levels)")
        if axis in ("seed", "topology"):
            raise err(f"{key}.axis", f"axis = {axis!r} is not a stress level; give a numeric scenario key")
        margin = spec.get("margin", "largest")
        if margin not in ("largest", "smallest"):
            raise err(f"{key}.margin", f"margin is 'largest' or 'smallest' (got {margin!r})")
        scale = spec.get("scale", 1.0)
        if scale != "dt" and (not isinstance(scale, (int, float)) or isinstance(scale, bool) or scale <= 0):
            raise err(f"{key}.scale", f"scale must be a number > 0 or 'dt' (levels in steps; got {scale!r})")
        values = spec["values"]
        listed = values.get("values") if isinstance(values, dict) else values
        if isinstance(listed, list) and len(listed) < 2:
            raise err(f"{key}.values", f"a stress needs at least 2 levels (got {listed!r})")
        vary = f.table(f"{key}.vary", tuple(spec.get("vary", {}) or ()), spec.get("vary", {}))
        if len(vary) > 1:
            raise err(f"{key}.vary", f"give at most one vary axis (got {list(vary)})")
        if set(vary) & {axis, "seed", "topology"}:
            raise err(f"{key}.vary", f"the vary axis must be another scenario key than {axis!r}, 'seed', 'topology'")
        pareto = spec.get("pareto")
        if pareto is not None and not isinstance(pareto, str):
            raise err(f"{key}.pareto", f"pareto must be a metric name, e.g. 'msg_rate' (got {pareto!r})")
        own_set = spec.get("set", {})
        if not isinstance(own_set, dict):
            raise err(f"{key}.set", "set must be a table of scenario overrides")
        stresses[part] = Stress(
            name=part,
            title=str(spec.get("title", axis)),
            axis=axis,
            largest=margin == "largest",
            scale=float(_dt_of(f, common)) * (1e3 if spec.get("unit") == "ms" else 1.0)
            if scale == "dt"
            else float(scale),
            unit=str(spec.get("unit", "")),
            vary=next(iter(vary), None),
            pareto=pareto,
            settings=json.dumps(own_set, sort_keys=True),
        )
        sweeps[part] = {
            "name": f"{name}-{part}",
            **common,
            "set": _merge(base_set, own_set),
            "common_disturbance": True,
            "controllers": controllers,
            "axes": {axis: spec["values"], **vary, "seed": {"count": seeds}},
        }
    if kind == "laws" and (len(controllers) < 2 or any(s.vary for s in stresses.values())):
        raise err(
            "controllers",
            "a laws study compares at least 2 controllers (the first is the reference) and has no vary axes",
        )
    f.run_spec({**next(iter(sweeps.values())), "law": "pndsc", "feedback": "state"})  # horizon, seed, laws: once
    study = f.study(
        StressStudy,
        name,
        seeds,
        sweeps,
        kind=kind,
        metric=metric,
        threshold=threshold,
        fraction=float(fraction),
        report_metrics=tuple(dict.fromkeys([metric, *metrics])),
        n_boot=n_boot,
        level=float(level),
        stresses=stresses,
    )
    from ..quantities import table as quantity_table

    known = set(quantity_table("metrics"))

    def metrics_known(part: str) -> None:
        if kind == "laws":
            known.update(_window_metrics(study, part, err, explicit="metrics" in report))
        for m in (*study.report_metrics, *((stresses[part].pareto,) if stresses[part].pareto else ())):
            if m not in known:
                raise err(f"stress.{part}", f"unknown metric {m!r}; known: {', '.join(sorted(known))}")

    f.check_parts(study, then=metrics_known)  # every sub-sweep checked by the sweep engine before anything runs
    return study


def _window_metrics(study: StressStudy, part: str, err, explicit: bool) -> set[str]:
    """The window metrics of a laws study's sub-sweep (:mod:`auvjax.transient`); without a
    ``[report] metrics`` list they join the report metrics, with ``e_tail_max`` and ``settle_time``."""
    from ..transient import from_scenario, metric_names, uses_windows

    scenario = study.checked[part].scenario
    if not uses_windows(scenario):
        raise err(
            "set",
            "a laws study needs the window metrics: set time.transient_deltas (window starts in s, e.g. "
            "[0.01, 0.1, 1.0]) in [set]",
        )
    names = metric_names(from_scenario(scenario).deltas)
    if not explicit:
        extra = (*names, "e_tail_max", "settle_time")
        object.__setattr__(study, "report_metrics", tuple(dict.fromkeys([*study.report_metrics, *extra])))
    return set(names)


# ---------------------------------------------------------------------------------------------
# Analysis


@dataclasses.dataclass(frozen=True)
class Margin:
    """A margin (module docstring): a grid value, its bootstrap interval, and how it is censored.

    ``index``/``lo``/``hi`` are positions in the levels ordered from least to most stressed;
    ``-1`` is "fails already at the least stressed level", ``n - 1`` with ``censored`` "never fails".
    """

    index: int
    lo: int
    hi: int
    n: int
    replicates: np.ndarray = dataclasses.field(repr=False)

    @property
    def censored(self) -> str | None:
        """``"beyond"``: no tested level failed; ``"before"``: the least stressed one failed already."""
        return "beyond" if self.index == self.n - 1 else "before" if self.index < 0 else None


def margin_index(contained: np.ndarray, fraction: float) -> np.ndarray:
    """Margin positions from contained flags ``(..., L, S)`` ordered least to most stressed:
    the last level before the first whose contained fraction is below ``fraction`` (``-1``: the
    first level fails; ``L - 1``: none fails)."""
    passes = np.mean(contained, axis=-1) >= fraction - 1e-12
    fails = ~passes
    first_fail = np.where(fails.any(-1), np.argmax(fails, axis=-1), passes.shape[-1])
    return first_fail - 1


def resamples(n_seeds: int, n_boot: int, seed: int = 11) -> np.ndarray:
    """``(n_boot, S)`` seed indices, drawn once and shared by every law, variant and level."""
    return np.random.default_rng(seed).integers(0, n_seeds, size=(n_boot, n_seeds))


def contained_fraction(contained: np.ndarray, level: float) -> stats.Estimate:
    """The contained fraction of ``(S,)`` flags with its exact (Clopper-Pearson) interval."""
    from scipy.stats import binomtest

    k, n = int(np.sum(contained)), int(contained.size)
    ci = binomtest(k, n).proportion_ci(level, method="exact")
    return stats.Estimate(k / n, float(ci.low), float(ci.high), level)


def paired(a: np.ndarray, b: np.ndarray, **kw) -> stats.PairedComparison | None:
    """:func:`auvjax.study.stats.paired_comparison`, or ``None`` with fewer than 2 seeds finite in both
    (every run of a level diverged: nothing to compare)."""
    if int(np.sum(np.isfinite(a) & np.isfinite(b))) < 2:
        return None
    return stats.paired_comparison(a, b, **kw)


def margin(contained: np.ndarray, fraction: float, idx: np.ndarray, level: float) -> Margin:
    """The margin of ``(L, S)`` contained flags with its percentile interval over ``idx``."""
    reps = margin_index(contained[:, idx].transpose(1, 0, 2), fraction)
    lo, hi = np.quantile(reps, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return Margin(int(margin_index(contained, fraction)), int(lo), int(hi), contained.shape[0], reps)


@dataclasses.dataclass
class Cell:
    """One (controller, variant) line of a stress: levels ordered least to most stressed."""

    controller: str
    variant: Any
    samples: dict[str, np.ndarray]  # metric -> (L, S)
    contained: np.ndarray  # (L, S) bool
    frac: list[stats.Estimate]
    point: dict[str, dict[str, list[stats.Estimate]]]  # metric -> "median"/"q95" -> per level
    diverged: np.ndarray  # (L,)
    margin: Margin
    degradation: list[stats.Estimate]  # per level: geometric-mean metric(level)/metric(level 0)

    @property
    def label(self) -> str:
        return self.controller if self.variant is None else f"{self.controller}, {self.variant}"


@dataclasses.dataclass
class StressResult:
    stress: Stress
    levels: np.ndarray  # numeric levels, least to most stressed (the swept labels)
    relative: bool
    vary_values: list[Any]
    cells: list[Cell]
    law_rows: list[tuple[str, str, int, stats.PairedComparison]]  # (ref, other, level, metric ratio)
    degradation_rows: list[tuple[str, str, int, stats.PairedComparison]]  # (ref, other, level, degradations)
    margin_rows: list[tuple[str, str, float, float, float]]  # (a, b, P(b > a), P(b == a), P(b < a))
    variant_rows: list[tuple[str, Any, int, stats.PairedComparison]]  # (controller, variant, level, ratio)
    pareto: list[dict[str, Any]]

    def level_text(self, i: int) -> str:
        v = self.levels[i] * self.stress.scale
        unit = "×" if self.relative else f" {self.stress.unit}".rstrip()
        return f"{v:g}{unit}"

    def margin_text(self, m: Margin, i: int | None = None) -> str:
        i = m.index if i is None else i
        below, beyond = ("<", "≥") if self.stress.largest else (">", "≤")  # what would be needed / was never reached
        if i < 0:
            return f"{below} {self.level_text(0)}"
        if i == m.n - 1:
            return f"{beyond} {self.level_text(i)}"
        return self.level_text(i)


@dataclasses.dataclass
class StressAnalysis:
    study: StressStudy
    results: dict[str, StressResult]


def _variant_text(name: str | None, value: Any) -> Any:
    return None if name is None else f"{name} = {value:g}" if isinstance(value, (int, float)) else f"{name} = {value}"


def _stress_result(study: StressStudy, part: str, store: Path) -> StressResult:
    from ..sweep import open_results, to_grid

    stress = study.stresses[part]
    sweep = study.sweep(part)
    ds = to_grid(open_results(store / part))
    ax = sweep.axis(stress.axis)
    levels = np.asarray(ax.labels, float)
    order = np.argsort(levels, kind="stable")
    if not stress.largest:
        order = order[::-1]
    relative = bool(ax.attrs.get("relative"))
    vary_values = list(ds[stress.vary].values) if stress.vary else [None]
    controllers = [str(c) for c in ds["controller"].values]
    kw = {"n_boot": study.n_boot, "level": study.level}
    idx = resamples(study.seeds, study.n_boot)
    names = list(dict.fromkeys([*study.report_metrics, *([stress.pareto] if stress.pareto else [])]))

    def take(var, c, w) -> np.ndarray:
        v = var.sel(controller=c)
        if stress.vary:
            v = v.sel({stress.vary: w})
        x = np.asarray(v.transpose(stress.axis, "seed", ...).values, float)[order]
        return x.max(axis=tuple(range(2, x.ndim))) if x.ndim > 2 else x  # per-axis metrics: the worst axis

    cells: list[Cell] = []
    for c in controllers:
        for w in vary_values:
            samples = {m: take(ds[m], c, w) for m in names}
            y = samples[study.metric]
            contained = np.isfinite(y) & (y < study.threshold)
            frac = [contained_fraction(contained[j], study.level) for j in range(len(levels))]
            point = {
                m: {
                    "median": [stats.median_ci(samples[m][j], seed=5, **kw) for j in range(len(levels))],
                    "q95": [stats.q95_ci(samples[m][j], seed=6, **kw) for j in range(len(levels))],
                }
                for m in study.report_metrics
            }
            diverged = take(ds["diverged"], c, w).astype(bool).sum(-1)
            degradation = []
            for j in range(len(levels)):
                ok = np.isfinite(y[j]) & np.isfinite(y[0]) & (y[j] > 0) & (y[0] > 0)
                if ok.sum() >= 2:
                    lr = stats.bootstrap(np.log(y[j][ok] / y[0][ok]), lambda v: np.mean(v, -1), seed=7, **kw)
                    degradation.append(stats.Estimate(*map(float, np.exp([lr.value, lr.lo, lr.hi])), study.level))
                else:
                    degradation.append(stats.Estimate(float("nan"), float("nan"), float("nan"), study.level))
            cells.append(
                Cell(
                    c,
                    _variant_text(stress.vary, w),
                    samples,
                    contained,
                    frac,
                    point,
                    diverged,
                    margin(contained, study.fraction, idx, study.level),
                    degradation,
                )
            )

    by = {(cell.controller, cell.variant): cell for cell in cells}
    law_rows, degradation_rows, margin_rows, variant_rows = [], [], [], []
    for w in [_variant_text(stress.vary, v) for v in vary_values]:
        ref = by[(controllers[0], w)]
        for c in controllers[1:]:
            other = by[(c, w)]
            for j in range(len(levels)):
                y0, y1 = ref.samples[study.metric][j], other.samples[study.metric][j]
                law_rows.append((ref.label, other.label, j, paired(y0, y1, seed=8, **kw)))
                if j > 0:
                    d0 = y0 / ref.samples[study.metric][0]
                    d1 = y1 / other.samples[study.metric][0]
                    degradation_rows.append((ref.label, other.label, j, paired(d0, d1, seed=9, **kw)))
            a, b = ref.margin.replicates, other.margin.replicates
            margin_rows.append(
                (ref.label, other.label, float(np.mean(b > a)), float(np.mean(b == a)), float(np.mean(b < a)))
            )
    if stress.vary:
        for c in controllers:
            ref = by[(c, _variant_text(stress.vary, vary_values[0]))]
            for v in vary_values[1:]:
                other = by[(c, _variant_text(stress.vary, v))]
                for j in range(len(levels)):
                    pc = paired(ref.samples[study.metric][j], other.samples[study.metric][j], seed=10, **kw)
                    variant_rows.append((c, other.variant, j, pc))
                a, b = ref.margin.replicates, other.margin.replicates
                margin_rows.append(
                    (ref.label, other.label, float(np.mean(b > a)), float(np.mean(b == a)), float(np.mean(b < a)))
                )

    pareto: list[dict[str, Any]] = []
    if stress.pareto:
        for cell in cells:
            for j in range(len(levels)):
                x = cell.samples[stress.pareto][j]
                x = x[np.isfinite(x)]
                mean = stats.bootstrap(x, lambda v: np.mean(v, -1), seed=12, **kw) if x.size >= 2 else None
                pareto.append({"cell": cell.label, "level": j, "x": mean, "y": cell.point[study.metric]["q95"][j]})
        for p in pareto:
            p["front"] = p["x"] is not None and not any(
                q is not p
                and q["x"] is not None
                and q["x"].value <= p["x"].value
                and q["y"].value <= p["y"].value
                and (q["x"].value < p["x"].value or q["y"].value < p["y"].value)
                for q in pareto
            )
    return StressResult(
        stress,
        levels[order],
        relative,
        vary_values,
        cells,
        law_rows,
        degradation_rows,
        margin_rows,
        variant_rows,
        pareto,
    )


def analyse_stress(study: StressStudy, out_dir: str | Path) -> StressAnalysis:
    """Every number of the report, from ``out_dir/store`` (module docstring)."""
    store = Path(out_dir) / STORE
    return StressAnalysis(study, {part: _stress_result(study, part, store) for part in study.stresses})
