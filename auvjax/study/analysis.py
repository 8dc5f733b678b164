"""The numbers of a study, from its stored results: per-point statistics, scaling fits,
Theorem 1 against measurement, and paired law comparisons.

Contract::

    analyse(study, out_dir) -> Analysis     # reads store/, computes everything, runs nothing

Conventions: the empirical ultimate bound of a run is its ``e_tail_max`` (docs/model.md §11); a
point's distribution is over its ``seeds`` disturbance realisations. Theorem 1 is evaluated
per point with q̄_i1 = max over the suprema seeds of ``sup_t ‖ν_id − α_i1‖`` and W̄ = max
over those seeds and the followers of ``sup_t ‖Ŵ_i‖_F``, for two windows: the whole run
(``all``, the literal reading: constants bounding every t) and the tail (``tail``: the
constants after the transient, where the ultimate bound lives). The bound is compared with
the 95 % quantile and with the maximum of ``e_tail_max`` over all the point's seeds; a ratio
below 1 would be a measured violation of the theorem.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from . import stats
from .bound import BoundInputs, BoundTerms, optimal_terms
from .config import POINT_METRICS, Study
from .paths import STORE, SUPREMA

WINDOWS = ("all", "tail")


@dataclasses.dataclass
class AxisResult:
    """One swept axis: labels, per-point statistics, fits, and Theorem 1 per point.

    ``samples[metric]`` is ``(P, S)``; ``point_stats[metric][q]`` lists one Estimate per point
    (``q`` in ``"median"``, ``"q95"``); ``fits[q]`` is the e_tail_max scaling fit of quantile
    ``q`` (numeric axes named in ``fit.axes``); ``bounds[(form, window)]`` lists one
    :class:`BoundTerms` per point; ``bound_fit[(form, window)]`` is the bound's own log-log
    slope ``(slope, intercept, OLS CI, R²)`` over its feasible points.
    """

    axis: str
    labels: list[Any]
    x: np.ndarray | None
    relative: bool
    samples: dict[str, np.ndarray]
    point_stats: dict[str, dict[str, list[stats.Estimate]]]
    diverged: np.ndarray
    fits: dict[float, stats.SlopeFit]
    qbar: dict[str, np.ndarray]
    wbar: dict[str, np.ndarray]
    bounds: dict[tuple[str, str], list[BoundTerms]]
    bound_fit: dict[tuple[str, str], tuple]
    reproduced: float


@dataclasses.dataclass
class CompareResult:
    """Paired comparisons against ``reference`` over the same seeds.

    ``rows`` holds ``(controller, metric, PairedComparison)``; ``samples[controller][metric]``
    is ``(S,)``.
    """

    controllers: list[str]
    reference: str
    rows: list[tuple[str, str, stats.PairedComparison]]
    samples: dict[str, dict[str, np.ndarray]]
    diverged: dict[str, int]
    medians: dict[str, dict[str, stats.Estimate]]


@dataclasses.dataclass
class Analysis:
    study: Study
    axes: dict[str, AxisResult]
    compare: CompareResult
    scenario: dict[str, Any]


def _grid(path: Path):
    from ..sweep import open_results, to_grid

    return to_grid(open_results(path))


def point_inputs(
    scenario: dict, fields: dict[str, np.ndarray], qbar: np.ndarray, wbar: float, dt: float
) -> BoundInputs:
    """:class:`BoundInputs` of one gain point: the scenario's values, ``fields`` overriding them."""
    from ..sweep.fields import base_value

    def get(name: str) -> np.ndarray:
        return np.asarray(fields[name] if name in fields else base_value(scenario, name), float)

    m = int(scenario["n_followers"])
    a = get("adjacency")
    degree = a[:m].sum(1)
    l1 = np.diag(degree) - a[:m, :m]
    return BoundInputs(
        k1=get("k1"),
        k2=get("k2"),
        xi=get("xi_gain"),
        mass=get("model.mass"),
        Gamma=get("Gamma"),
        kappa=get("kappa"),
        degree=degree,
        sigma_min_l1=float(np.linalg.svd(l1, compute_uv=False).min()),
        qbar=np.asarray(qbar, float),
        wbar=float(wbar),
        td=float(get("td_steps")) * dt,
    )


def _axis_result(study: Study, axis: str, store: Path, sup) -> AxisResult:
    sweep = study.sweep(axis)
    ax = sweep.axis(axis)
    ds = _grid(store / axis).isel(controller=0)
    samples = {name: np.asarray(ds[name].transpose(axis, "seed").values, float) for name in POINT_METRICS}
    diverged = np.asarray(ds["diverged"].transpose(axis, "seed").values).sum(1)
    kw = {"n_boot": study.n_boot, "level": study.level}
    point_stats = {
        name: {
            "median": [stats.median_ci(row, seed=j, **kw) for j, row in enumerate(samples[name])],
            "q95": [stats.q95_ci(row, seed=j, **kw) for j, row in enumerate(samples[name])],
        }
        for name in POINT_METRICS
    }
    labels = [lab.item() if hasattr(lab, "item") else lab for lab in ax.labels]
    numeric = ax.attrs.get("kind") == "field" and np.asarray(ax.labels).dtype.kind in "iuf" and "values" not in ax.attrs
    x = np.asarray(labels, float) if numeric else None
    fits = {}
    if x is not None and axis in study.fit_axes and np.sum(x > 0) >= 2:
        fits = {q: stats.scaling_fit(x, samples["e_tail_max"], q, seed=1, **kw) for q in study.quantiles}
    sel = sup.where(sup.axis == axis, drop=True)
    qbar, wbar = {}, {}
    for window in WINDOWS:
        suffix = "_sup" if window == "all" else "_tail_sup"
        qbar[window] = np.asarray(sel[f"filter_err{suffix}"].max("seed").values)  # (P, M)
        wbar[window] = np.asarray(sel[f"w_norm{suffix}"].max(("seed", "follower")).values)  # (P,)
    stored = samples["e_tail_max"][:, : sup.sizes["seed"]]
    again = np.asarray(sel["e_tail_max"].values, float)
    ok = np.isfinite(stored) & np.isfinite(again)
    reproduced = (
        float(np.max(np.abs(again[ok] - stored[ok]) / np.maximum(np.abs(stored[ok]), 1e-300))) if ok.any() else np.nan
    )
    bounds: dict[tuple[str, str], list[BoundTerms]] = {}
    bound_fit: dict[tuple[str, str], tuple] = {}
    for form in study.forms:
        for window in WINDOWS:
            terms = []
            for p in range(ax.size):
                fields = {f: np.asarray(v)[p] for f, v in ax.fields.items()}
                inp = point_inputs(sweep.scenario, fields, qbar[window][p], wbar[window][p], sweep.dt)
                terms.append(optimal_terms(inp, form=form))
            bounds[(form, window)] = terms
            if x is not None:
                b = np.array([t.bound for t in terms])
                keep = np.isfinite(b) & (x > 0)
                if keep.sum() >= 2:
                    bound_fit[(form, window)] = stats.loglog_fit(x[keep], b[keep], level=study.level)
    return AxisResult(
        axis,
        labels,
        x,
        bool(ax.attrs.get("relative", False)),
        samples,
        point_stats,
        diverged,
        fits,
        qbar,
        wbar,
        bounds,
        bound_fit,
        reproduced,
    )


def _compare_result(study: Study, store: Path) -> CompareResult:
    ds = _grid(store / "compare")
    controllers = [str(c) for c in ds["controller"].values]
    reference = controllers[0]
    samples: dict[str, dict[str, np.ndarray]] = {c: {} for c in controllers}
    for name in study.compare_metrics:
        if name not in ds:
            continue
        var = ds[name]
        for c in controllers:
            v = var.sel(controller=c)
            if "dof" in v.dims:
                for d in v["dof"].values:
                    samples[c][f"{name}[{d}]"] = np.asarray(v.sel(dof=d).values, float)
            else:
                samples[c][name] = np.asarray(v.values, float)
    rows = []
    kw = {"n_boot": study.n_boot, "level": study.level}
    for c in controllers[1:]:
        for metric, values in samples[c].items():
            ref = samples[reference].get(metric)
            if ref is not None:
                rows.append((c, metric, stats.paired_comparison(ref, values, seed=2, **kw)))
    medians = {c: {k: stats.median_ci(v, seed=3, **kw) for k, v in samples[c].items()} for c in controllers}
    diverged = {c: int(np.asarray(ds["diverged"].sel(controller=c).values).sum()) for c in controllers}
    return CompareResult(controllers, reference, rows, samples, diverged, medians)


def analyse(study: Study, out_dir: str | Path) -> Analysis:
    """Every number of the report, from ``out_dir/store`` (module docstring)."""
    import xarray as xr

    store = Path(out_dir) / STORE
    with xr.open_dataset(store / SUPREMA, engine="h5netcdf") as sup:
        sup = sup.load()
    axes = {axis: _axis_result(study, axis, store, sup) for axis in study.axes}
    return Analysis(study, axes, _compare_result(study, store), dict(study.sweep(study.axes[0]).scenario))
