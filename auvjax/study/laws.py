"""The laws study: what PNDSC's advantage over NDSC is, measured (``auvjax study laws``).

Contract::

    run_profiles(study, store, log) -> Path         # the NN-error profile pass (resumable)
    analyse_laws(study, out_dir) -> LawsAnalysis     # the numbers, from the store; runs nothing

A laws study is a stress-study file (:mod:`auvjax.study.stress`, ``study = "laws"``) whose
``[stress.NAME]`` tables each sweep one scenario key (the initial-offset scale, ``Gamma``,
``k1``, the predictor's initial value, a link delay, the thrust limits) over ``controllers x
values x seeds``, every run starting from its own random initial state (:mod:`auvjax.initial`,
the same draw for every law of a replicate: the comparison is paired). The first controller
is the reference (PNDSC); per level, for every report metric (the window metrics of
:mod:`auvjax.transient`, ``nn_err_transient_max``, ``e_tail_max``, ...):

- the **paired ratio** ``other / reference`` per seed, its geometric mean with a BCa
  bootstrap CI over the seeds, and the fraction of seeds where the other law's value is the
  larger (:func:`auvjax.study.stats.paired_comparison`);

and from a second pass over the same runs (same parameters and keys, so the same
trajectories) that keeps the **NN-error profile** ``P(t) = max over the samples t_k in a bin
of max_i ‖f̂_i(t_k) − f_i(t_k)‖`` on log-spaced time bins (the sample ``t = 0`` alone, then
``per_decade`` bins per decade from ``dt`` to the end; :class:`NNErrorProfile`):

- the **crossover time** of a seed: the start of the first bin from which the other law's
  profile stays below the reference's in every later bin up to the end of the run
  (:func:`auvjax.transient.crossover_time` on the bins; NaN when it is not below in the last
  bin), and the reverse one (from which the reference stays below); its median with a
  bootstrap CI over the seeds that cross, and the fraction that cross;
- the median over seeds of the running ratio ``P_other(t) / P_ref(t)`` per bin.

The profile pass is stored as ``store/profiles.nc`` (with the study's identity; rebuilt when
missing or stale). Its resolution is the bin (``10^(1/per_decade)``, 12 % at 20 per decade).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import _io
from . import stats
from .kind import StudyPass, stored_with_identity
from .stress import StressStudy, paired

PROFILES = "profiles.nc"
#: Log-spaced bins per decade of the NN-error profile.
PER_DECADE = 20


def profile_starts(n_steps: int, per_decade: int = PER_DECADE) -> np.ndarray:
    """First step of every profile bin: ``0`` (the sample ``t = 0``), then the distinct
    ``floor(10^(j / per_decade))`` below ``n_steps``."""
    top = math.ceil(math.log10(max(n_steps, 2)) * per_decade) + 1
    steps = np.unique(np.floor(10.0 ** (np.arange(top) / per_decade)).astype(np.int64))
    return np.concatenate([[0], steps[steps < n_steps]])


@dataclasses.dataclass(frozen=True)
class NNErrorProfile:
    """Reducer of the NN-error profile (module docstring): ``nn_err_profile`` ``(n_bins,)`` per run."""

    per_decade: int = PER_DECADE

    def init(self, cfg, params, state):
        import jax.numpy as jnp

        n = profile_starts(cfg.n_steps, self.per_decade).size
        return jnp.zeros((n,) + state.eta.shape[2:], state.eta.dtype)

    def update(self, cfg, params, acc, data):
        import jax
        import jax.numpy as jnp

        from ..layout import reduce_leading
        from ..metrics import component_sq

        s = data.sample
        peak = jnp.sqrt(reduce_leading(component_sq(s.f_hat - s.f), 1, "max"))
        starts = jnp.asarray(profile_starts(cfg.n_steps, self.per_decade), jnp.int32)
        b = jnp.searchsorted(starts, data.k, side="right") - 1
        cur = jax.lax.dynamic_index_in_dim(acc, b, keepdims=False)
        return jax.lax.dynamic_update_index_in_dim(acc, jnp.maximum(cur, peak), b, 0)

    def finalize(self, cfg, params, acc, dead):
        import jax.numpy as jnp

        return {"nn_err_profile": acc if dead is None else jnp.where(dead, jnp.nan, acc)}


def _groups(study: StressStudy) -> list[list[str]]:
    """Stresses whose sub-sweeps share a scenario (one static structure): one compiled batch per law."""
    import json

    groups: dict[str, list[str]] = {}
    for part in study.stresses:
        groups.setdefault(json.dumps(study.sweep(part).scenario, sort_keys=True, default=str), []).append(part)
    return list(groups.values())


def run_profiles(study: StressStudy, store: Path, log: Callable[[str], None]) -> Path:
    """The NN-error profile pass over every stress, level, controller and seed; writes ``profiles.nc``.

    The stresses that share a scenario run as one batch per controller (every field any of them
    varies, at its scenario value where another stress varies it), with the keys of the sweeps
    (replicate ``j``: ``run_key(seed, j)``), so every run repeats one of the store's."""
    import jax
    import jax.numpy as jnp
    import xarray as xr

    from ..disturbance import run_key
    from ..simulation import simulate_batch
    from ..sweep.fields import base_value

    path = store / PROFILES
    if stored_with_identity(path, study.identity):
        log(f"profiles: {path} is stored; skipped")
        return path
    data, t0, s = {}, time.perf_counter(), study.seeds
    for parts in _groups(study):
        first = study.sweep(parts[0])
        axes = [study.sweep(p).axis(study.stresses[p].axis) for p in parts]
        names = sorted({f for ax in axes for f in ax.fields})
        base = {f: np.asarray(base_value(first.scenario, f)) for f in names}
        batch = {
            f: np.concatenate(
                [
                    np.asarray(ax.fields[f]) if f in ax.fields else np.broadcast_to(base[f], (ax.size,) + base[f].shape)
                    for ax in axes
                ]
            )
            for f in names
        }
        batch = {f: np.repeat(v, s, axis=0) for f, v in batch.items()}
        n_points = sum(ax.size for ax in axes)
        replicate = np.tile(np.arange(s), n_points)
        keys = jax.vmap(run_key)(jnp.full(n_points * s, first.seed, jnp.uint32), jnp.asarray(replicate, jnp.uint32))
        rows = []
        for c in first.controllers:
            log(f"profiles: [{', '.join(parts)}] {c.label}: {n_points} levels x {s} seeds x {first.n_steps} steps")
            result = simulate_batch(
                first.scenario,
                batch,
                keys=keys,
                x64=first.x64,
                law=c.law,
                feedback=c.feedback,
                law_options=dict(c.options),
                duration=first.duration,
                dt=first.dt,
                integrator=first.integrator,
                disturbance=first.disturbance,
                reducers=(NNErrorProfile(),),
            )
            rows.append(np.asarray(result.metrics["nn_err_profile"], float).reshape(n_points, s, -1))
        rows = np.stack(rows)  # (C, points, S, bins)
        at = 0
        for part, ax in zip(parts, axes):
            dims = (f"{part}__controller", f"{part}__level", "seed", "bin")
            data[f"{part}__profile"] = (dims, rows[:, at : at + ax.size])
            data[f"{part}__t"] = (("bin",), profile_starts(first.n_steps) * first.dt)
            at += ax.size
    wall = time.perf_counter() - t0
    ds = xr.Dataset(data, coords={"seed": np.arange(s)}, attrs={"identity": study.identity, "wall_s": wall})
    _io.write_bytes_atomic(path, ds.to_netcdf(engine="h5netcdf"))
    log(f"profiles: done in {wall:.1f} s; wrote {path}")
    return path


#: The profile pass as the framework runs it, after the parts (:mod:`auvjax.study.kind`).
PROFILES_PASS = StudyPass("profiles", PROFILES, run_profiles)


# ---------------------------------------------------------------------------------------------
# Analysis


@dataclasses.dataclass
class Crossover:
    """When ``other``'s profile drops below the reference's for good (``below = "other"``), or the reverse."""

    below: str
    times: np.ndarray  # (S,) NaN: no crossover
    median: stats.Estimate | None
    frac: float


@dataclasses.dataclass
class LawsResult:
    part: str
    axis: str
    title: str
    levels: np.ndarray
    labels: list[str]
    reference: str
    others: list[str]
    samples: dict[str, np.ndarray]  # metric -> (C, L, S)
    ratios: dict[str, list[list[stats.PairedComparison | None]]]  # metric -> [other][level]
    crossover: list[list[tuple[Crossover, Crossover]]]  # [other][level] -> (other below, reference below)
    t_bins: np.ndarray
    running: np.ndarray  # (others, L, bins) median over seeds of P_other / P_ref
    profile_median: np.ndarray  # (C, L, bins)
    diverged: np.ndarray  # (C, L) runs that diverged


@dataclasses.dataclass
class LawsAnalysis:
    study: StressStudy
    results: dict[str, LawsResult]


def _crossover(t: np.ndarray, a: np.ndarray, b: np.ndarray, below: str, kw: dict) -> Crossover:
    from ..transient import crossover_time

    times = crossover_time(t, a, b)
    ok = np.isfinite(times)
    est = stats.median_ci(times[ok], seed=13, **kw) if ok.sum() >= 2 else None
    return Crossover(below, times, est, float(ok.mean()))


def _level_labels(ax, scale: float, unit: str) -> list[str]:
    rel = bool(ax.attrs.get("relative"))
    return [f"{float(v) * scale:g}{'×' if rel else (' ' + unit if unit else '')}" for v in np.asarray(ax.labels, float)]


def _result(study: StressStudy, part: str, store: Path, profiles) -> LawsResult:
    from ..sweep import open_results, to_grid

    stress = study.stresses[part]
    sweep = study.sweep(part)
    ds = to_grid(open_results(store / part))
    ax = sweep.axis(stress.axis)
    controllers = [str(c) for c in ds["controller"].values]
    kw = {"n_boot": study.n_boot, "level": study.level}
    samples = {}
    for m in study.report_metrics:
        x = np.asarray(ds[m].transpose("controller", stress.axis, "seed", ...).values, float)
        samples[m] = x.max(axis=tuple(range(3, x.ndim))) if x.ndim > 3 else x
    ratios = {
        m: [[paired(v[0, j], v[c, j], seed=8, **kw) for j in range(ax.size)] for c in range(1, len(controllers))]
        for m, v in samples.items()
    }
    prof = np.asarray(profiles[f"{part}__profile"].values, float)  # (C, L, S, bins)
    t = np.asarray(profiles[f"{part}__t"].values, float)
    crossover = [
        [
            (
                _crossover(t, prof[c, j], prof[0, j], controllers[c], kw),
                _crossover(t, prof[0, j], prof[c, j], controllers[0], kw),
            )
            for j in range(ax.size)
        ]
        for c in range(1, len(controllers))
    ]
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a level where every run diverged: NaN
        running = np.nanmedian(prof[1:] / prof[:1], axis=2)
        profile_median = np.nanmedian(prof, axis=2)
    return LawsResult(
        part=part,
        axis=stress.axis,
        title=stress.title,
        levels=np.asarray(ax.labels, float),
        labels=_level_labels(ax, stress.scale, stress.unit),
        reference=controllers[0],
        others=controllers[1:],
        samples=samples,
        ratios=ratios,
        crossover=crossover,
        t_bins=t,
        running=running,
        profile_median=profile_median,
        diverged=np.asarray(ds["diverged"].transpose("controller", stress.axis, "seed").values, bool).sum(-1),
    )


def analyse_laws(study: StressStudy, out_dir: str | Path) -> LawsAnalysis:
    """Every number of the laws report, from ``out_dir/store`` (module docstring)."""
    import xarray as xr

    from .paths import STORE

    store = Path(out_dir) / STORE
    with xr.open_dataset(store / PROFILES, engine="h5netcdf") as profiles:
        profiles = profiles.load()
    return LawsAnalysis(study, {part: _result(study, part, store, profiles) for part in study.stresses})


def reference_level(r: LawsResult) -> int:
    """The level the headline reads: the one labelled 1 (the scenario's value, or a relative 1×), else the first."""
    hits = np.nonzero(np.isclose(r.levels, 1.0))[0]
    return int(hits[0]) if hits.size else 0
