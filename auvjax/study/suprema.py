"""The ultimate-bound study's Theorem 1 pass: the suprema q̄_i1 and W̄ of every gain point.

Contract::

    sup_points(study) -> (fields, points)     # every gain point of every axis, base values elsewhere
    run_suprema(study, store, log) -> Path    # the pass (skipped when stored); writes store/suprema.nc
    SUPREMA_PASS                              # the pass as the framework runs it (auvjax.study.kind)

It runs once, after the sweeps, as one compiled batch over every gain point and the first
``sup_seeds`` replicates, with the very PRNG keys the engine used (``run_key(seed,
replicate)``), so its runs are the stored runs (checked: its ``e_tail_max`` is compared with
the store's). The reducer is :class:`auvjax.study.supremum.Suprema` (docs/model.md §14).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import _io
from .config import Study
from .kind import StudyPass, stored_with_identity
from .paths import SUPREMA


def sup_points(study: Study) -> tuple[dict[str, np.ndarray], list[tuple[str, int, Any]]]:
    """Field arrays over every gain point of every axis (base values elsewhere), and the point list.

    Returns ``(fields, points)``: ``fields[name]`` is ``(P, ...)`` for every field any axis
    sets; ``points[p] = (axis, index, label)``.
    """
    from ..sweep.fields import base_value

    points: list[tuple[str, int, Any]] = []
    per_point: list[dict[str, np.ndarray]] = []
    names: set[str] = set()
    sweeps = {axis: study.sweep(axis) for axis in study.axes}
    for axis in study.axes:
        ax = sweeps[axis].axis(axis)
        names |= set(ax.fields)
        for i in range(ax.size):
            points.append((axis, i, ax.labels[i].item() if hasattr(ax.labels[i], "item") else ax.labels[i]))
            per_point.append({f: np.asarray(v)[i] for f, v in ax.fields.items()})
    scenario = next(iter(sweeps.values())).scenario
    fields = {}
    for name in sorted(names):
        base = base_value(scenario, name)
        fields[name] = np.stack([np.broadcast_to(pp.get(name, base), base.shape) for pp in per_point])
    return fields, points


def run_suprema(study: Study, store: Path, log: Callable[[str], None]) -> Path:
    """The q̄_i1 / W̄ pass (:mod:`auvjax.study.supremum`) over every gain point; writes ``suprema.nc``."""
    import jax
    import jax.numpy as jnp
    import xarray as xr

    from ..disturbance import run_key
    from ..simulation import simulate_batch
    from .supremum import SUP_NAMES, Suprema

    path = store / SUPREMA
    if stored_with_identity(path, study.identity):
        log(f"suprema: {path} is stored; skipped")
        return path
    fields, points = sup_points(study)
    first = study.sweep(study.axes[0])
    s = study.sup_seeds
    n_points = len(points)
    batch = {name: np.repeat(v, s, axis=0) for name, v in fields.items()}
    replicate = np.tile(np.arange(s), n_points)
    keys = jax.vmap(run_key)(jnp.full(n_points * s, first.seed, jnp.uint32), jnp.asarray(replicate, jnp.uint32))
    log(
        f"suprema: {n_points} gain points x {s} seeds = {n_points * s} runs x {first.n_steps} steps, one compiled batch"
    )
    from ..sweep import runner as engine_runner

    engine_runner._listen_compiles()
    t0, compiled_before = time.perf_counter(), engine_runner._compile_seconds[0]
    result = simulate_batch(
        first.scenario,
        batch,
        keys=keys,
        x64=first.x64,
        law=first.controllers[0].law,
        feedback=first.controllers[0].feedback,
        law_options=dict(first.controllers[0].options),
        duration=first.duration,
        dt=first.dt,
        integrator=first.integrator,
        disturbance=first.disturbance,
        reducers=(Suprema(),),
    )
    metrics = result.metrics
    sups = {name: metrics[name] for name in SUP_NAMES}
    wall, compile_s = time.perf_counter() - t0, engine_runner._compile_seconds[0] - compiled_before
    m = sups[SUP_NAMES[0]].shape[-1]
    data = {k: (("point", "seed", "follower"), v.reshape(n_points, s, m)) for k, v in sups.items()}
    data["e_tail_max"] = (("point", "seed"), metrics["e_tail_max"].reshape(n_points, s))
    coords = {
        "axis": ("point", [p[0] for p in points]),
        "index": ("point", [p[1] for p in points]),
        "label": ("point", [str(p[2]) for p in points]),
        "seed": np.arange(s),
        "follower": [f"F{i + 1}" for i in range(m)],
    }
    ds = xr.Dataset(data, coords=coords, attrs={"identity": study.identity, "wall_s": wall, "compile_s": compile_s})
    _io.write_bytes_atomic(path, ds.to_netcdf(engine="h5netcdf"))
    log(f"suprema: {n_points * s} runs in {wall:.1f} s (compile {compile_s:.1f} s); wrote {path}")
    return path


def suprema_timing(path: Path, measured: float) -> dict[str, Any]:
    """The pass's timing, from its file: wall (``measured`` in a file without it) and compile seconds, runs."""
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return {
            "wall_s": float(ds.attrs.get("wall_s", measured)),
            **({"compile_s": float(ds.attrs["compile_s"])} if "compile_s" in ds.attrs else {}),
            "runs": int(ds.sizes["point"] * ds.sizes["seed"]),
        }


SUPREMA_PASS = StudyPass("suprema", SUPREMA, run_suprema, timing=suprema_timing)
