"""The fleet-size study: how containment scales with the number of followers (``auvjax study fleet``).

Contract::

    fleet_from_dict(data, path, text) -> FleetStudy     # check a fleet-study file; nothing runs
    analyse_fleet(study, out_dir) -> FleetAnalysis      # the numbers, from the store; runs nothing
    report(study, out_dir, manifest) -> Report          # report.md lines, fleet_size.png, summary.json

Every fleet size ``M`` is one sub-sweep of the generated fleet ``fleet:M`` (:func:`auvjax.fleet.fleet_scenario`:
``M`` followers on a grid inside the regular polygon of the leaders, a k-nearest-neighbour or
communication-range graph with Assumption 1 enforced) over ``controllers x seeds``, on the sweep
engine and its store (:func:`auvjax.study.runner.run_study`: resumable, locked, atomic). Seed
``j`` is ``run_key(seed, j)`` for every law at one size (paired); sizes differ in their
vehicles, so they are compared as independent samples.

What is reported per law and size: the contained fraction (``metric < threshold``, default
``e_tail_max < 0.1 m``; a diverged run does not contain) with its exact Clopper-Pearson
interval; the median and 95 % quantile of every report metric (default ``e_tail_max`` and
``settle_time``) with BCa CIs over the seeds (:mod:`auvjax.study.stats`); the runs that
diverged; and, between consecutive sizes, nothing is fitted: the table and the figure show
the trend as measured.

File keys::

    kind = "study"; study = "fleet"
    name, description
    fleet = [5, 10, 20, 50]            # follower counts (each >= 1)
    leaders = 3; topology = "knn"; k = 3   # or topology = "geometric" with range = ... (fleet:M keys)
    [set]                              # scenario overrides for every size
    duration, dt, seed = 0, seeds = 20, x64 = false, integrator = "rk4"
    controllers = [{ law = "pndsc", feedback = "state" }, ...]   # default: PNDSC and NDSC
    [contain] metric = "e_tail_max"; threshold = 0.1
    [report] metrics = ["e_tail_max", "settle_time"]
    [stats] n_boot = 2000; level = 0.95
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..reporting import pyplot, save_figure
from . import stats
from .kind import RUN_KEYS, TABLE_KEYS, CheckedStudy, Report, StudyFile, manifest_note
from .paths import STORE
from .stress import contained_fraction

TOP_KEYS = ("study", "name", "description", "fleet", "leaders", "topology", "k", "range", "set", *RUN_KEYS, *TABLE_KEYS)
#: Keys that change the analysis only (left out of the study's identity).
ANALYSIS_KEYS = ("contain", "report", "stats", "name", "description")
DEFAULT_CONTROLLERS = ({"law": "pndsc", "feedback": "state"}, {"law": "ndsc", "feedback": "state"})


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class FleetStudy(CheckedStudy):
    """A checked fleet-size study (module docstring); ``sweeps`` maps ``M<size>`` to its sweep dict.
    Its identity leaves out the analysis keys (they only need ``--report-only``)."""

    kind: str = "fleet"
    fleet: tuple[int, ...]
    metric: str
    threshold: float
    report_metrics: tuple[str, ...]
    n_boot: int
    level: float
    analysis_keys = ANALYSIS_KEYS


def _scenario_name(m: int | str, data: Mapping[str, Any]) -> str:
    """``fleet:M[,key=value]`` for size ``m`` and the file's fleet keys."""
    keys = [f"{k}={data[k]}" for k in ("leaders", "topology", "k", "range") if k in data]
    return ",".join([f"fleet:{m}", *keys])


def fleet_from_dict(data: Mapping[str, Any], path: str | None = None, text: str | None = None) -> FleetStudy:
    """Check a parsed fleet-study file (every problem a :class:`StudyError` naming its key)."""
    from ..quantities import table as quantity_table

    f = StudyFile(data, path, text, unknown="each")
    f.take_top(TOP_KEYS)
    data, err = f.data, f.err

    fleet = data.get("fleet")
    if (
        not isinstance(fleet, list)
        or not fleet
        or not all(isinstance(m, int) and not isinstance(m, bool) for m in fleet)
    ):
        raise err("fleet", "fleet must be a non-empty list of follower counts, e.g. fleet = [5, 20, 100]")
    if min(fleet) < 1 or len(set(fleet)) != len(fleet):
        raise err("fleet", f"fleet sizes must be distinct and >= 1 (got {fleet})")
    seeds = f.seeds(20)
    contain = f.table("contain", ("metric", "threshold"))
    report = f.table("report", ("metrics",))
    f.table("stats", ("n_boot", "level"))
    metric = str(contain.get("metric", "e_tail_max"))
    threshold = f.threshold(contain)
    metrics = f.metrics("report.metrics", report.get("metrics", ["e_tail_max", "settle_time"]), nonempty=False)
    known = set(quantity_table("metrics"))
    for m in (metric, *metrics):
        if m not in known:
            raise err("report.metrics" if m != metric else "contain.metric", f"unknown metric {m!r}")
    n_boot, level = f.stats(min_level=0.5)
    common = f.horizon()
    controllers = data.get("controllers", [dict(c) for c in DEFAULT_CONTROLLERS])
    name = f.name("fleet")
    sweeps = {
        f"M{m}": {
            "name": f"{name}-M{m}",
            "scenario": _scenario_name(m, data),
            **common,
            "set": dict(data.get("set", {})),
            "common_disturbance": True,
            "controllers": controllers,
            "axes": {"seed": {"count": seeds}},
        }
        for m in fleet
    }
    study = f.study(
        FleetStudy,
        name,
        seeds,
        sweeps,
        fleet=tuple(fleet),
        metric=metric,
        threshold=threshold,
        report_metrics=tuple(dict.fromkeys([metric, *metrics])),
        n_boot=n_boot,
        level=level,
    )
    # each size checked by the sweep engine (its scenario too) before anything runs; a fleet:M spec
    # the generator refuses names the size
    f.check_parts(study, name_error=lambda part, exc: err("fleet", f"fleet size {part[1:]}: {exc}"))
    return study


@dataclasses.dataclass(frozen=True)
class FleetRow:
    """One law at one fleet size."""

    controller: str
    followers: int
    edges: int
    contained: stats.Estimate
    median: Mapping[str, stats.Estimate]
    q95: Mapping[str, stats.Estimate]
    diverged: int
    seeds: int


@dataclasses.dataclass(frozen=True)
class FleetAnalysis:
    rows: list[FleetRow]
    controllers: list[str]


def analyse_fleet(study: FleetStudy, out_dir: str | Path) -> FleetAnalysis:
    """The numbers of the report, from the study's store (runs nothing)."""
    from ..sweep import open_results, to_grid

    store = Path(out_dir) / STORE
    kw = {"n_boot": study.n_boot, "level": study.level}
    rows: list[FleetRow] = []
    controllers: list[str] = []
    for m, part in zip(study.fleet, study.sweeps):
        ds = to_grid(open_results(store / part))
        edges = int(np.count_nonzero(np.asarray(study.sweep(part).scenario["adjacency"])))
        for c in [str(v) for v in ds["controller"].values]:
            if c not in controllers:
                controllers.append(c)
            samples = {name: _take(ds, name, c) for name in study.report_metrics}
            y = samples[study.metric]
            y = y.max(axis=tuple(range(1, y.ndim))) if y.ndim > 1 else y
            rows.append(
                FleetRow(
                    controller=c,
                    followers=m,
                    edges=edges,
                    contained=contained_fraction(np.isfinite(y) & (y < study.threshold), study.level),
                    median={n: stats.median_ci(_worst(v), seed=5, **kw) for n, v in samples.items()},
                    q95={n: stats.q95_ci(_worst(v), seed=6, **kw) for n, v in samples.items()},
                    diverged=int(_take(ds, "diverged", c).astype(bool).sum()),
                    seeds=study.seeds,
                )
            )
    return FleetAnalysis(rows, controllers)


def _take(ds, name: str, controller: str) -> np.ndarray:
    """Metric ``name`` of one law, seeds first."""
    return np.asarray(ds[name].sel(controller=controller).transpose("seed", ...).values, float)


def _worst(x: np.ndarray) -> np.ndarray:
    """A per-axis metric at its largest axis (per seed)."""
    return x.max(axis=tuple(range(1, x.ndim))) if x.ndim > 1 else x


def _estimate(e: stats.Estimate, name: str = "", last: float = float("inf")) -> str:
    """``value [lo, hi]``; diverged runs count as +inf (:func:`auvjax.study.stats.quantile_ci`);
    a ``settle_time`` at the last step ``last`` reads "not settled"."""
    if name == "settle_time" and e.value >= last - 1e-9:
        return "not settled" if e.lo >= last - 1e-9 else f"not settled [{e.lo:.4g}, not settled]"
    return f"{e.value:.4g} [{e.lo:.4g}, {e.hi:.4g}]".replace("inf", "∞")


def plot_fleet(an: FleetAnalysis, study: FleetStudy, path: Path) -> Path:
    """Median (with its CI) and 95 % quantile of each report metric against the fleet size."""
    plt = pyplot()
    names = study.report_metrics
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        for c in an.controllers:
            rows = [r for r in an.rows if r.controller == c]
            m = np.array([r.followers for r in rows])
            med = np.array([[r.median[name].value, r.median[name].lo, r.median[name].hi] for r in rows])
            q95 = np.array([r.q95[name].value for r in rows])
            line = ax.plot(m, med[:, 0], "o-", label=f"{c} median")[0]
            ax.fill_between(m, med[:, 1], med[:, 2], color=line.get_color(), alpha=0.2)
            ax.plot(m, q95, "s--", color=line.get_color(), label=f"{c} 95 % quantile")
        if name == study.metric:
            ax.axhline(study.threshold, color="k", lw=0.8, ls=":", label=f"threshold {study.threshold:g}")
        ax.set_xscale("log")
        values = np.array([r.median[name].value for r in an.rows] + [r.q95[name].value for r in an.rows])
        finite = values[np.isfinite(values)]
        if finite.size and finite.min() > 0 and finite.max() / finite.min() >= 20:
            ax.set_yscale("log")  # e_tail_max over decades
        ax.set_xlabel("followers M")
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def _summary(an: FleetAnalysis) -> dict[str, Any]:
    def est(e: stats.Estimate) -> dict[str, float]:
        return {"value": e.value, "lo": e.lo, "hi": e.hi, "level": e.level}

    return {
        "rows": [
            {
                "controller": r.controller,
                "followers": r.followers,
                "edges": r.edges,
                "contained_fraction": est(r.contained),
                "median": {k: est(v) for k, v in r.median.items()},
                "q95": {k: est(v) for k, v in r.q95.items()},
                "diverged": r.diverged,
                "seeds": r.seeds,
            }
            for r in an.rows
        ]
    }


def report(study: FleetStudy, out: Path, manifest: Mapping[str, Any]) -> Report:
    """The report of the stored fleet-size study (:class:`~auvjax.study.kind.Report`)."""
    an = analyse_fleet(study, out)
    png = plot_fleet(an, study, out / "fleet_size.png")
    sweep = study.sweep(next(iter(study.sweeps)))
    lines = [f"# Fleet-size study `{study.name}`", ""]
    if study.description:
        lines += [study.description, ""]
    lines += [
        "## What was run",
        "",
        (
            f"- Fleets `{_scenario_name('M', study.data)}` for M = {', '.join(map(str, study.fleet))} "
            "(`auvjax.fleet.fleet_scenario`): M followers on a grid inside the leaders' polygon, a generated "
            "graph with Assumption 1 enforced."
        ),
        (
            f"- Laws: {', '.join(an.controllers)}; {study.seeds} disturbance seeds per law and size "
            f"(paired across laws at one size); {sweep.duration:g} s at dt = {sweep.dt:g} s, "
            f"{'float64' if sweep.x64 else 'float32'}."
        ),
        (
            f"- Contained: `{study.metric} < {study.threshold:g}`; intervals: exact (Clopper-Pearson) for "
            f"fractions, bootstrap over seeds ({study.n_boot} resamples) for medians and 95 % quantiles, at "
            f"{study.level:.0%}; a run that diverged counts as larger than every finite value (∞)."
        ),
    ]
    timings = manifest.get("timings", {})
    wall = sum(float(t.get("wall_s") or 0) for k, t in timings.items() if k.startswith("M"))
    if wall:
        lines.append(f"- Simulation wall time: {wall:.0f} s over {len(study.fleet)} sizes.")
    last = sweep.n_steps * sweep.dt - sweep.dt  # t of the last step: settle_time there means never settled
    lines += ["", "## Containment against fleet size", ""]
    head = ["law", "M", "edges", "contained", "diverged"]
    for n in study.report_metrics:
        head += [f"{n} median", f"{n} 95 % quantile"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in an.rows:
        cells = [
            r.controller,
            str(r.followers),
            str(r.edges),
            f"{r.contained.value:.0%} [{r.contained.lo:.0%}, {r.contained.hi:.0%}]",
            f"{r.diverged}/{r.seeds}",
        ]
        for n in study.report_metrics:
            cells += [_estimate(r.median[n], n, last), _estimate(r.q95[n], n, last)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        (
            '`settle_time` (the last time a follower\'s `|e_i|` exceeds 0.1 m, docs/model.md §11) reads "not settled" '
            f"where it is the last step ({last:g} s): the run had not settled by the end of the horizon."
        ),
        "",
        f"![fleet size]({png.name})",
        "",
        "## Files",
        "",
        f"- `{STORE}/M<size>/results.nc`: every run's metrics (open with `auvjax.sweep.open_results`).",
        manifest_note(),
        "",
    ]
    return Report(lines, _summary(an), [png])
