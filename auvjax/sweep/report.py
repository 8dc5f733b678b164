"""Figures and a markdown summary of a finished sweep (``auvjax report DIR``).

Contract::

    make_report(out_dir, *, metric="e_tail_max", axes=None, reduce=("median", "max"),
                out=None, top=10) -> list[Path]

Writes into ``out`` (default ``DIR/report``): for each pair of swept dimensions (or the pair
``axes``) a heatmap of ``metric`` with every other dimension reduced by each of ``reduce``;
for each swept dimension a line of the median with a min-max band over the other dimensions
(over seeds when seeds are all that is left); a divergence map (fraction of diverged runs);
a histogram when only seeds vary; and ``summary.md`` with the counts, timings, the figures
and the ``top`` best runs. Diverged runs have NaN metrics and are left out of every
reduction; cells where all runs diverged are drawn grey.
"""

from __future__ import annotations

import itertools
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_bytes_atomic
from ..reporting import fmt, pyplot, save_figure
from .store import open_results, to_grid
from .toml import SweepError

REDUCERS = {"median": np.nanmedian, "max": np.nanmax, "min": np.nanmin, "mean": np.nanmean}
MAX_PAIRS = 10


def metric_names(ds: Any) -> list[str]:
    """Scalar per-run numeric metrics of a results dataset."""
    return sorted(k for k, v in ds.data_vars.items() if v.dims == ("run",) and v.dtype.kind in "fiu")


def _fmt(value: Any) -> str:
    """Floats to 3 significant digits; integers, strings and the rest exactly."""
    return fmt(value) if isinstance(value, (float, np.floating)) else str(value)


def _reduce(values: np.ndarray, how: str, axis: tuple[int, ...]) -> np.ndarray:
    if not axis:
        return values
    with warnings.catch_warnings():  # all-diverged cells give all-NaN slices: expected, drawn grey
        warnings.simplefilter("ignore", RuntimeWarning)
        return REDUCERS[how](values, axis=axis)


def _pair(values: np.ndarray, how: str, dims: list[str], x: str, y: str) -> np.ndarray:
    """``values`` reduced over every dimension but ``x`` and ``y``, as rows ``y``, columns ``x``."""
    data = _reduce(values, how, tuple(i for i, d in enumerate(dims) if d not in (x, y)))
    return data.T if dims.index(x) < dims.index(y) else data


def _numeric(labels: np.ndarray) -> bool:
    return labels.dtype.kind in "fiu"


def _log_spaced(labels: np.ndarray) -> bool:
    if not _numeric(labels) or len(labels) < 3 or np.any(labels <= 0):
        return False
    return labels.max() / labels.min() >= 20


def _norm(values: np.ndarray):
    from matplotlib.colors import LogNorm, Normalize

    finite = values[np.isfinite(values)]
    if finite.size and finite.min() > 0 and finite.max() / finite.min() > 100:
        return LogNorm(finite.min(), finite.max())
    return Normalize(*(finite.min(), finite.max()) if finite.size else (0, 1))


def _heat(ax, data: np.ndarray, x: str, y: str, grid: Any, title: str, norm=None, cmap="viridis"):
    cmap = pyplot().get_cmap(cmap).with_extremes(bad="0.8")
    image = ax.imshow(np.ma.masked_invalid(data), origin="lower", aspect="auto", cmap=cmap, norm=norm or _norm(data))
    for axis_name, setter, labeler in ((x, ax.set_xticks, ax.set_xticklabels), (y, ax.set_yticks, ax.set_yticklabels)):
        labels = grid[axis_name].values
        step = max(1, len(labels) // 12)
        setter(np.arange(len(labels))[::step])
        labeler([_fmt(v) for v in labels[::step]], rotation=45 if axis_name == x and len(labels) > 6 else 0)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title, fontsize=9)
    return image


def make_report(
    out_dir: str | Path,
    *,
    metric: str = "e_tail_max",
    axes: tuple[str, str] | None = None,
    reduce: tuple[str, ...] = ("median", "max"),
    out: str | Path | None = None,
    top: int = 10,
) -> list[Path]:
    """Write the report of the sweep in ``out_dir`` (module docstring); returns the files written."""
    plt = pyplot()
    ds = open_results(out_dir)
    valid = metric_names(ds)
    if metric not in valid:
        raise SweepError(f"unknown metric {metric!r}; valid metrics: {valid}")
    bad = [r for r in reduce if r not in REDUCERS]
    if bad or not reduce:
        raise SweepError(f"unknown reduction(s) {bad}; valid: {sorted(REDUCERS)}")
    grid = to_grid(ds)
    dims = json.loads(ds.attrs["dims"])
    swept = [d for d in dims if grid.sizes[d] > 1 and d != "seed"]
    if axes is not None:
        unknown = [a for a in axes if a not in dims]
        if unknown or len(set(axes)) != 2:
            raise SweepError(f"--axes needs two different dimensions of this sweep; valid: {dims} (got {list(axes)})")
        pairs = [tuple(axes)]
    else:
        pairs = list(itertools.combinations(swept, 2))[:MAX_PAIRS]
    out = Path(out) if out is not None else Path(out_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    values = grid[metric].values
    diverged = grid["diverged"].values.astype(float)
    written: list[Path] = []

    def save(fig, name: str) -> None:
        written.append(save_figure(fig, out / name, crop=True))

    for x, y in pairs:
        others = [d for d in dims if d not in (x, y) and grid.sizes[d] > 1]
        fig, panels = plt.subplots(
            1, len(reduce), figsize=(5.2 * len(reduce), 4.2), squeeze=False, layout="constrained"
        )
        for ax, how in zip(panels[0], reduce):
            data = _pair(values, how, dims, x, y)
            fig.colorbar(_heat(ax, data, x, y, grid, f"{metric}: {how} over {', '.join(others) or 'nothing'}"), ax=ax)
        save(fig, f"heatmap_{metric}_{x}_{y}.png")

    for x in swept:
        others = tuple(i for i, d in enumerate(dims) if d != x)
        med, lo, hi = (_reduce(values, h, others) for h in ("median", "min", "max"))
        labels = grid[x].values
        pos = labels if _numeric(labels) else np.arange(len(labels))
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.fill_between(pos, lo, hi, alpha=0.3, label="min-max")
        ax.plot(pos, med, "o-", ms=3, label="median")
        if not _numeric(labels):
            step = max(1, len(labels) // 15)
            ax.set_xticks(pos[::step], [str(v) for v in labels[::step]], rotation=45, ha="right")
        elif _log_spaced(labels):
            ax.set_xscale("log")
        finite = np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
        if finite.size and finite.min() > 0 and finite.max() / finite.min() > 100:
            ax.set_yscale("log")
        band = ", ".join(dims[i] for i in others if grid.sizes[dims[i]] > 1) or "nothing"
        ax.set_xlabel(x)
        ax.set_ylabel(metric)
        ax.set_title(f"{metric} vs {x} (band over {band})", fontsize=9)
        ax.legend(fontsize=8)
        save(fig, f"line_{metric}_{x}.png")

    if pairs:
        x, y = pairs[0]
        frac = _pair(diverged, "mean", dims, x, y)
        fig, ax = plt.subplots(figsize=(5.2, 4.2))
        fig.colorbar(
            _heat(ax, frac, x, y, grid, "fraction of runs diverged", _norm(np.array([0.0, 1.0])), "Reds"), ax=ax
        )
        save(fig, f"divergence_{x}_{y}.png")
    elif swept:
        x = swept[0]
        frac = _reduce(diverged, "mean", tuple(i for i, d in enumerate(dims) if d != x))
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.bar(np.arange(len(frac)), frac, color="tab:red")
        ax.set_xticks(np.arange(len(frac)), [_fmt(v) for v in grid[x].values], rotation=45, ha="right")
        ax.set_ylim(0, 1)
        ax.set_ylabel("fraction diverged")
        ax.set_title(f"divergence vs {x}", fontsize=9)
        save(fig, f"divergence_{x}.png")
    if not swept:
        fig, ax = plt.subplots(figsize=(6, 4))
        finite = values[np.isfinite(values)]
        ax.hist(finite, bins=min(50, max(5, finite.size // 10)))
        ax.set_xlabel(metric)
        ax.set_ylabel("runs")
        ax.set_title(f"{metric} over {ds.sizes['run']} runs ({int(np.sum(diverged))} diverged)", fontsize=9)
        save(fig, f"hist_{metric}.png")

    summary = out / "summary.md"
    write_bytes_atomic(summary, _summary(out_dir, ds, metric, dims, grid, written, top).encode())
    written.append(summary)
    return written


def _summary(out_dir, ds, metric: str, dims: list[str], grid, figures: list[Path], top: int) -> str:
    from .manifest import read_manifest

    manifest = read_manifest(out_dir) or {}
    n = ds.sizes["run"]
    div = int(ds["diverged"].values.sum())
    vals = ds[metric].values
    finite = vals[np.isfinite(vals)]
    lines = [f"# Sweep `{ds.attrs['sweep_name']}`", ""]
    if ds.attrs.get("description"):
        lines += [ds.attrs["description"], ""]
    shape = " x ".join(f"{d} {grid.sizes[d]}" for d in dims)
    lines += [
        f"- file: `{ds.attrs['sweep_file']}` (sha256 `{ds.attrs['sweep_sha256'][:16]}`)",
        f"- runs: {n} = {shape}; {ds.attrs['n_steps']} steps of {ds.attrs['dt']} s ({ds.attrs['duration']} s)",
        f"- diverged: {div} ({100 * div / max(n, 1):.1f} %)",
    ]
    timing = manifest.get("timing")
    if timing:
        dev = manifest.get("device", {})
        lines.append(
            f"- time: {timing['wall_s']:.1f} s wall, {timing['run_steps']:.3g} run-steps, "
            f"{(timing['run_steps_per_s'] or 0):.3g} run-steps/s, compile {timing['compile_s']:.1f} s "
            f"({dev.get('local_devices')} x {dev.get('platform')} device(s) on {dev.get('cpu')}, "
            f"{dev.get('processes')} process(es))"
        )
    if finite.size:
        lines.append(
            f"- `{metric}` over non-diverged runs: min {finite.min():.4g}, median {np.median(finite):.4g}, max {finite.max():.4g}"
        )
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    order = np.argsort(np.where(np.isfinite(vals), vals, np.inf), kind="stable")[: max(0, top)]
    order = [i for i in order if np.isfinite(vals[i])]
    shown = [d for d in dims if grid.sizes[d] > 1] or dims[:1]
    extra = [m for m in ("e_peak", "settle_time", "tau_energy") if m in ds and m != metric]
    lines += ["", f"## Best {len(order)} runs by `{metric}` (lowest)", ""]
    lines.append("| run | " + " | ".join(shown + [metric] + extra) + " |")
    lines.append("|" + "---|" * (2 + len(shown) + len(extra)))
    for i in order:
        cells = [str(int(ds["run"].values[i]))] + [_fmt(ds[d].values[i]) for d in shown]
        cells += [_fmt(ds[m].values[i]) for m in [metric] + extra]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
