"""Running a study: its sub-sweeps on the sweep engine, then the suprema pass (resumable).

Contract::

    run_study(study, out_dir, *, force=False, log=None, progress=False) -> StudyRun

Layout of ``out_dir``::

    study.json            the study file's text, its identity hash, status and timings
    store/<part>/         one sweep-engine folder per axis and one for the law comparison
                          (results.nc: metrics over run, axes as coordinates; manifest.json)
    store/suprema.nc      q̄_i1 and W̄ estimates for Theorem 1 (dims point x seed x follower)
    report.md, *.png      written by :mod:`auvjax.study.report`

Every part is resumed by the engine (only missing chunks run); the suprema pass runs once,
after the sweeps, as one compiled batch over every gain point and the first ``sup_seeds``
replicates, with the very PRNG keys the engine used (``run_key(seed, replicate)``), so its
runs are the stored runs (checked: its ``e_tail_max`` is compared with the store's).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_json_atomic
from .config import Study, StudyError
from .paths import MANIFEST, STORE, SUPREMA


@dataclasses.dataclass
class StudyRun:
    """What :func:`run_study` did: timings per part (seconds) and where the results are."""

    out_dir: Path
    timings: dict[str, dict[str, float]]
    wall_s: float


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _write_json(path: Path, obj: Any) -> None:
    write_json_atomic(path, obj, default=str)


def read_manifest(out_dir: str | Path) -> dict[str, Any] | None:
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        raise StudyError(f"{path} is not valid JSON; remove the folder or pass --force") from None


def _check_dir(out: Path, study: Study, force: bool) -> dict[str, Any]:
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {str(out)!r} exists and is not a folder")
    manifest = read_manifest(out)
    if manifest is None:
        if out.exists() and any(out.iterdir()) and not force:
            raise StudyError(f"{out} is not empty and holds no study; give a new --out folder or pass --force")
        return {"identity": study.identity, "created": _now(), "timings": {}}
    if manifest.get("identity") != study.identity and not force:
        raise StudyError(
            f"{out} holds a different study ({manifest.get('name')!r}, other settings); "
            "give a new --out folder, or pass --force to discard it"
        )
    if manifest.get("identity") != study.identity:
        return {"identity": study.identity, "created": _now(), "timings": {}}
    return manifest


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
        base = (
            np.asarray(base_value(scenario, name)) if name != "adjacency" else np.asarray(scenario["adjacency"], float)
        )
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
    if path.is_file():
        with xr.open_dataset(path, engine="h5netcdf") as old:
            if old.attrs.get("identity") == study.identity:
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
    t0 = time.perf_counter()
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
    wall = time.perf_counter() - t0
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
    ds = xr.Dataset(data, coords=coords, attrs={"identity": study.identity, "wall_s": wall})
    tmp = path.with_name(f".{path.name}.tmp")
    ds.to_netcdf(tmp, engine="h5netcdf")
    os.replace(tmp, path)
    log(f"suprema: {n_points * s} runs in {wall:.1f} s; wrote {path}")
    return path


def run_study(
    study: Study,
    out_dir: str | Path,
    *,
    force: bool = False,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
    report: bool = True,
) -> StudyRun:
    """Run every part of ``study`` into ``out_dir`` (resuming), then write the report."""
    from ..sweep import run_sweep

    say = log or (lambda _msg: None)
    out = Path(out_dir)
    manifest = _check_dir(out, study, force)
    out.mkdir(parents=True, exist_ok=True)
    store = out / STORE
    store.mkdir(exist_ok=True)
    manifest.update(name=study.name, text=study.text, path=study.path, status="running")
    _write_json(out / MANIFEST, manifest)
    timings: dict[str, dict[str, float]] = dict(manifest.get("timings", {}))
    t_start = time.perf_counter()
    for part in study.sweeps:
        sweep = study.sweep(part)
        say(f"[{part}] {sweep.n_runs} runs ({' x '.join(map(str, sweep.shape))}: {', '.join(sweep.dims)})")
        run_sweep(sweep, store / part, force=force, log=lambda msg: say(f"  {msg}"), progress=progress)
        engine = json.loads((store / part / "manifest.json").read_text()).get("timing", {})
        timings[part] = {
            "wall_s": engine.get("wall_s"),
            "compile_s": engine.get("compile_s"),
            "runs": sweep.n_runs,
            "run_steps": sweep.n_runs * sweep.n_steps,
        }
        manifest["timings"] = timings
        _write_json(out / MANIFEST, manifest)
    t0 = time.perf_counter()
    path = run_suprema(study, store, say)
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as ds:
        timings["suprema"] = {
            "wall_s": float(ds.attrs.get("wall_s", time.perf_counter() - t0)),
            "runs": int(ds.sizes["point"] * ds.sizes["seed"]),
        }
    manifest.update(timings=timings, status="complete", finished=_now())
    _write_json(out / MANIFEST, manifest)
    if report:
        from .report import write_report

        t0 = time.perf_counter()
        for p in write_report(study, out):
            say(f"wrote {p}")
        timings["report"] = {"wall_s": time.perf_counter() - t0}
        manifest["timings"] = timings
        _write_json(out / MANIFEST, manifest)
    return StudyRun(out, timings, time.perf_counter() - t_start)
