"""Running a study: its sub-sweeps on the sweep engine, then the suprema pass (resumable).

Contract::

    run_study(study, out_dir, *, force=False, log=None, progress=False, report=True) -> StudyRun
                                     # an ultimate-bound Study or a StressStudy (auvjax.study.stress)
    report_only(study, out_dir, log=None) -> list[Path]   # rewrite the report of a finished study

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

The folder follows :mod:`auvjax.runfolder`: locked while a study runs (a second ``auvjax
study`` on it exits 2 naming it), refused when ``study.json`` is another study's (unless
``--force``, which removes only what a study writes), every file written atomically, an
``OSError`` in one line. A rerun of a finished study whose parts are intact rewrites nothing,
the report included (it is written only when missing); ``--report-only`` rewrites it.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import _io
from ..runfolder import FolderKind
from .config import Study, StudyError
from .paths import MANIFEST, STORE, SUPREMA
from .stress import StressStudy


@dataclasses.dataclass
class StudyRun:
    """What :func:`run_study` did: timings per part (seconds) and where the results are."""

    out_dir: Path
    timings: dict[str, dict[str, float]]
    wall_s: float


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


#: The folder rules of a study (:mod:`auvjax.runfolder`); a ``study.json`` from before it had a
#: ``format`` is read as one.
FOLDER = FolderKind(
    "study",
    MANIFEST,
    "auvjax-study/1",
    (MANIFEST, STORE, "report.md", "summary.json", "*.png"),
    error=StudyError,
    store_error=StudyError,
    legacy=True,
)
_RESUMES = "run the same command again: it resumes (what is stored is kept)"


def _prepare(out: Path, study: Study, force: bool, say: Callable[[str], None]) -> dict[str, Any]:
    """The manifest to go on with (this study's, or a new one); refuse another study's folder."""
    manifest, problem = FOLDER.load(out)
    if force:
        FOLDER.clear(out)
        manifest = None
    else:
        FOLDER.refuse_other(out, manifest, study.identity, f"a different study ({(manifest or {}).get('name')!r})")
        if problem:  # every part and the suprema declare whose they are: the engine checks them
            say(f"{problem}: rebuilding it (each stored part is checked against this study)")
        elif manifest is None:
            FOLDER.refuse_foreign(out)
    return manifest or {"identity": study.identity, "created": _now(), "timings": {}}


#: The fewest runs per call a shared layout uses; parts whose runs have no larger common
#: divisor keep their own chunk sizes (and compile once per call size).
MIN_SHARED_CALL = 32


def shared_layout(sweeps: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, int | None]]:
    """The parts of a study laid out alike, so that they share one compile per controller.

    Parts with the same scenario, horizon, dtype and records form one family. Every part of a
    family batches the union of the family's axis fields (at the scenario's value where its own
    axes leave them), runs with the family's largest weight ring buffer, and calls the engine
    with one number of runs: the greatest common divisor of the parts' runs per controller,
    lowered to a divisor that fits every part's own chunk size (memory and the per-call cap of
    :func:`auvjax.sweep.plan.make_plan`); a family whose call would be under
    :data:`MIN_SHARED_CALL` keeps each part's own layout. The results are those of each part run alone, bit for bit
    (tested): a batched constant, a larger ring buffer for ``td_steps = 1`` and the chunk size
    change nothing but the compiles.

    Returns ``(sweeps, chunk_sizes)``, both keyed by part; a chunk size is ``None`` where the
    part keeps its own.
    """
    import jax

    from ..sweep.plan import make_plan, ring_capacity

    local = jax.local_devices()  # the per-call cap of the devices the parts will run on, as run_sweep plans
    families: dict[str, list[str]] = {}
    for part, sweep in sweeps.items():
        same = (sweep.scenario, sweep.x64, sweep.duration, sweep.dt, sweep.integrator, sweep.disturbance)
        key = json.dumps([*same, sweep.save_every], sort_keys=True, default=str)
        families.setdefault(key, []).append(part)
    out, sizes = dict(sweeps), dict.fromkeys(sweeps)
    for parts in families.values():
        if len(parts) < 2:
            continue
        members = [sweeps[p] for p in parts]
        fields = tuple(sorted({f for sw in members for axis in sw.axes for f in axis.fields}))
        capacity = max(ring_capacity(sw) for sw in members)
        laid = [dataclasses.replace(sw, batch_fields=fields, buffer_capacity=capacity) for sw in members]
        call = math.gcd(*(sw.n_runs // len(sw.controllers) for sw in laid))
        limit = min(
            g.chunk_size for sw in laid for g in make_plan(sw, n_devices=len(local), platform=local[0].platform).groups
        )
        call = max((d for d in range(1, min(call, limit) + 1) if call % d == 0), default=1)
        if call < MIN_SHARED_CALL:  # no call size to share: each part keeps its own layout
            continue
        for part, sw in zip(parts, laid):
            out[part] = sw
            sizes[part] = call
    return out, sizes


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


def suprema_stored(study: Study, store: Path) -> bool:
    """Whether ``store`` holds this study's suprema (a damaged file holds none: it is rebuilt)."""
    import xarray as xr

    try:
        with xr.open_dataset(store / SUPREMA, engine="h5netcdf") as old:
            return old.attrs.get("identity") == study.identity
    except MemoryError:
        raise
    except Exception:  # noqa: BLE001 - missing or unreadable
        return False


def run_suprema(study: Study, store: Path, log: Callable[[str], None]) -> Path:
    """The q̄_i1 / W̄ pass (:mod:`auvjax.study.supremum`) over every gain point; writes ``suprema.nc``."""
    import jax
    import jax.numpy as jnp
    import xarray as xr

    from ..disturbance import run_key
    from ..simulation import simulate_batch
    from .supremum import SUP_NAMES, Suprema

    path = store / SUPREMA
    if suprema_stored(study, store):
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


def run_study(
    study: Study | StressStudy,
    out_dir: str | Path,
    *,
    force: bool = False,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
    report: bool = True,
) -> StudyRun:
    """Run every part of ``study`` into ``out_dir`` (resuming), then write the report.

    The folder is locked while it runs, and refused when it holds another study (unless
    ``force``: the study's own files are removed first). A finished study with intact parts
    is read, not rewritten (its report is written only when missing; :func:`report_only`
    rewrites it). An ``OSError`` ends in one :class:`StudyError` line.
    """
    say = log or (lambda _msg: None)
    out = Path(out_dir)
    FOLDER.check_path(out)
    with FOLDER.os_errors(_RESUMES), FOLDER.lock(out, readonly_ok=True):
        return _run(study, out, force, say, progress, report)


def report_only(study: Study, out_dir: str | Path, log: Callable[[str], None] | None = None) -> list[Path]:
    """Rewrite the report of the finished study in ``out_dir`` from its stored results (locked)."""
    write_report = _writer(study)
    out = Path(out_dir)
    with FOLDER.os_errors("run the same command again"), FOLDER.lock(out):
        manifest = FOLDER.read(out)
        if manifest is None or manifest.get("status") != "complete":
            raise StudyError(f"{out} holds no finished study; run without --report-only first")
        FOLDER.refuse_other(out, manifest, study.identity, f"a different study ({manifest.get('name')!r})")
        written = write_report(study, out)
    for p in written:
        (log or (lambda _msg: None))(f"wrote {p}")
    return written


def _run(study: Study, out: Path, force: bool, say: Callable[[str], None], progress: bool, report: bool) -> StudyRun:
    from ..sweep import run_sweep
    from ..sweep.manifest import read_manifest
    from ..sweep.runner import finished_plan

    manifest = _prepare(out, study, force, say)
    done = manifest.get("status") == "complete"  # finished: written again only where a part was repaired
    store = out / STORE
    if not done:
        manifest.update(name=study.name, text=study.text, path=study.path, status="running")
        FOLDER.write(out, manifest)
    timings: dict[str, dict[str, float]] = dict(manifest.get("timings", {}))
    t_start = time.perf_counter()
    repaired = False
    laid, calls = shared_layout({part: study.sweep(part) for part in study.sweeps})
    for part in study.sweeps:
        sweep = laid[part]
        say(f"[{part}] {sweep.n_runs} runs ({' x '.join(map(str, sweep.shape))}: {', '.join(sweep.dims)})")
        intact = finished_plan(sweep, store / part) is not None
        run_sweep(sweep, store / part, chunk_size=calls[part], log=lambda msg: say(f"  {msg}"), progress=progress)
        if intact and done:
            continue
        repaired = repaired or done
        engine = (read_manifest(store / part) or {}).get("timing", {})
        timings[part] = {
            "wall_s": engine.get("wall_s"),
            "compile_s": engine.get("compile_s"),
            "runs": sweep.n_runs,
            "run_steps": sweep.n_runs * sweep.n_steps,
        }
        manifest["timings"] = timings
        FOLDER.write(out, manifest)
    bound = isinstance(study, Study)  # the ultimate-bound study's Theorem 1 pass; stress studies have none
    repaired = repaired or (bound and done and not suprema_stored(study, store))
    if getattr(study, "kind", None) == "laws":  # the laws study's NN-error profile pass
        from .laws import PROFILES, run_profiles

        t1 = time.perf_counter()
        fresh = not (store / PROFILES).is_file()
        run_profiles(study, store, say)
        if fresh or not done:
            timings["profiles"] = {"wall_s": time.perf_counter() - t1}
        repaired = repaired or (done and fresh)
    t0 = time.perf_counter()
    path = run_suprema(study, store, say) if bound else None
    if done and not repaired:
        if report and not (out / "report.md").is_file():
            _write_report(study, out, manifest, timings, say)
        else:
            say(f"study {study.name}: already complete: {out} (nothing rewritten; --report-only rewrites the report)")
        return StudyRun(out, timings, time.perf_counter() - t_start)
    if path is not None:
        import xarray as xr

        with xr.open_dataset(path, engine="h5netcdf") as ds:
            timings["suprema"] = {
                "wall_s": float(ds.attrs.get("wall_s", time.perf_counter() - t0)),
                **({"compile_s": float(ds.attrs["compile_s"])} if "compile_s" in ds.attrs else {}),
                "runs": int(ds.sizes["point"] * ds.sizes["seed"]),
            }
    manifest.update(timings=timings, status="complete", finished=_now())
    FOLDER.write(out, manifest)
    if report:
        _write_report(study, out, manifest, timings, say)
    return StudyRun(out, timings, time.perf_counter() - t_start)


def _writer(study) -> Callable[[Any, Path], list[Path]]:
    """The report writer of ``study``: the ultimate-bound report, or a stress study's."""
    if isinstance(study, Study):
        from .report import write_report
    elif study.kind == "fleet":
        from .fleet import write_report
    elif study.kind == "laws":
        from .laws_report import write_report
    else:
        from .stress_report import write_report
    return write_report


def _write_report(study, out: Path, manifest: dict[str, Any], timings: dict, say: Callable[[str], None]) -> None:
    write_report = _writer(study)
    t0 = time.perf_counter()
    for p in write_report(study, out):
        say(f"wrote {p}")
    timings["report"] = {"wall_s": time.perf_counter() - t0}
    manifest["timings"] = timings
    FOLDER.write(out, manifest)
