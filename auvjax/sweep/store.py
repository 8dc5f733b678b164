"""The result store: one netCDF file per chunk, merged into ``results.nc`` (xarray).

Contract::

    write_chunk(out_dir, chunk, metrics, records=None, attrs=None)  # durable and atomic
    check_chunk(out_dir, chunk, sweep, plan) -> str | None  # why the chunk is not stored, or None
    chunk_done(out_dir, chunk, sweep, plan) -> bool
    chunk_identity(path) -> (identity, plan record) | None  # what a chunk file says it belongs to
    merge(out_dir, sweep, plan) -> Path                     # results.nc (+ records.nc)
    check_results(out_dir, sweep, plan) -> str | None       # why the merged files must be rebuilt
    open_results(out_dir) -> xarray.Dataset                 # flat 'run' dimension
    to_grid(ds) -> xarray.Dataset                           # Cartesian dims (controller, *axes)
    open_records(out_dir) -> xarray.Dataset | None          # saved samples of the saved runs

A chunk counts as stored only when its file opens and reads to the end, and holds this
sweep's identity, this plan, the chunk's runs and the expected variables and shapes; the
merge checks every chunk again, so a damaged, truncated or foreign file is never merged.
Every file is written whole in memory, then by :func:`auvjax._io.write_bytes_atomic`
(temporary file, ``fsync``, ``os.replace``, ``fsync`` of the folder): a full disk or a
read-only file system surfaces as an ``OSError`` with nothing half-written left behind
(HDF5 writing straight to a full disk can crash the process instead).

Layout of ``results.nc``: dimension ``run`` (the global run index, C order over
``(controller, *axes)``), the metrics of docs/model.md §11 as variables (``tau_peak`` over ``dof``,
per-follower metrics over ``follower``; NaN where a run diverged, ``diverged`` True), and
one coordinate per sweep dimension giving each run's label (``controller``, ``k1``, ...),
so ``ds.where(ds.kappa == 0.01)`` or :func:`to_grid` then ``.sel(k1=5)`` work directly.
A ``topology`` axis adds ``adjacency`` ``(run, receiver, sender)``. Every variable and
coordinate has CF ``units`` and ``long_name`` (:mod:`auvjax.sweep.cf`); an axis coordinate
says ``relative`` (1: its labels are factors on the scenario's ``base_value``).
``ds.attrs`` holds ``Conventions``, ``sweep_dims`` (the dimension names, space-separated) and
the sweep (name, file hash, identity, shape, axis metadata and the base scenario as JSON).
The gridded view without auvjax, in xarray::

    ds = xr.open_dataset("results.nc"); grid = ds.set_index(run=ds.attrs["sweep_dims"].split()).unstack("run")

Why netCDF (HDF5, via xarray's ``h5netcdf`` engine) rather than zarr or Parquet: a chunk is
one small file, so "write to a temporary name then ``os.replace``" makes it atomic on any
POSIX file system (a zarr store is a directory of files); the labelled N-d layout (metrics
over run x dof x follower, records over run x time x follower x dof) is native, which a flat
Parquet table is not; and netCDF/HDF5 is read without Python by MATLAB (``ncread``),
Octave, Julia and ncview, which the researchers we replace a MATLAB loop for already use.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._io import write_bytes_atomic
from .cf import annotate
from .plan import Chunk, Plan
from .spec import Sweep, axis_labels
from .toml import SweepError

RESULTS = "results.nc"
RECORDS = "records.nc"
CHUNKS = "chunks"
ENGINE = "h5netcdf"
DOF = ["surge", "sway", "yaw"]


class StoreError(SweepError):
    """A result file that cannot be used (unreadable, another sweep's): one line, exit code 2."""


def _xr():
    import xarray

    return xarray


def chunk_path(out_dir: str | Path, chunk: Chunk) -> Path:
    return Path(out_dir) / CHUNKS / f"{chunk.name}.nc"


def _metric_dims(name: str, arr: np.ndarray) -> tuple[str, ...]:
    if arr.ndim == 1:
        return ("run",)
    if name.endswith("_per_follower"):
        return ("run", "follower")
    if arr.ndim == 2 and arr.shape[1] == 3:
        return ("run", "dof")
    return ("run",) + tuple(f"{name}_dim{i}" for i in range(1, arr.ndim))


#: Records over other axes than (node, dof): the channel's (docs/model.md §15).
_RECORD_DIMS = {"msg_age": ("follower", "sender"), "msg_count": ("sender",), "mode": ()}


def _record_dims(name: str, arr: np.ndarray) -> tuple[str, ...]:
    if name in _RECORD_DIMS:
        return ("run", "time") + _RECORD_DIMS[name]
    if arr.ndim == 4:  # (run, time, node, dof)
        return ("run", "time", "leader" if name == "leaders" else "follower", "dof")
    return ("run", "time") + tuple(f"{name}_dim{i}" for i in range(2, arr.ndim))


def atomic_write(ds: Any, path: Path) -> None:
    """Encode ``ds`` as netCDF in memory, then write it durably and atomically to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, ds.to_netcdf(engine=ENGINE))


def write_chunk(
    out_dir: str | Path,
    chunk: Chunk,
    metrics: dict[str, np.ndarray],
    records: dict[str, np.ndarray] | None = None,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Store one chunk's metrics (and records), rows in ``chunk.runs`` order.

    ``attrs`` should carry ``identity`` (the sweep's) and ``plan`` (the plan record as JSON):
    :func:`check_chunk` requires both, and a folder whose manifest is lost is resumed from them.
    """
    xr = _xr()
    data = {k: (_metric_dims(k, np.asarray(v)), np.asarray(v)) for k, v in metrics.items()}
    coords: dict[str, Any] = {"run": chunk.runs}
    if records is not None:
        coords["time"] = records["t"]
        data.update({f"rec_{k}": (_record_dims(k, v), v) for k, v in records.items() if k != "t"})
    ds = xr.Dataset(data, coords=coords, attrs=dict(attrs or {}, chunk=chunk.index, group=chunk.group))
    path = chunk_path(out_dir, chunk)
    atomic_write(ds, path)
    return path


def chunk_attrs(sweep: Sweep, plan: Plan) -> dict[str, Any]:
    """The attributes :func:`check_chunk` requires of this sweep's chunk files."""
    return {"identity": sweep.identity, "plan": json.dumps(plan.record(), sort_keys=True)}


def _read(path: Path) -> Any:
    """The whole file, loaded (so a truncated file fails here, not later)."""
    xr = _xr()
    with xr.open_dataset(io.BytesIO(path.read_bytes()), engine=ENGINE) as ds:
        return ds.load()


def _try_read(path: Path) -> tuple[Any, str | None]:
    try:
        return _read(path), None
    except FileNotFoundError:
        return None, "missing"
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - h5py/h5netcdf/xarray raise many types for a damaged file
        why = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        size = path.stat().st_size if path.exists() else 0
        return None, f"unreadable ({'empty file' if size == 0 else f'{size} bytes: {why}'})"


def _expected_metrics(sweep: Sweep, plan: Plan, chunk: Chunk) -> tuple[str, ...]:
    return plan.groups[chunk.group].controller.metrics


def _chunk_problem(ds: Any, sweep: Sweep, plan: Plan, chunk: Chunk) -> str | None:
    if ds.attrs.get("identity") != sweep.identity:
        return f"belongs to another sweep (identity {str(ds.attrs.get('identity'))[:12]})"
    if "plan" in ds.attrs and ds.attrs["plan"] != json.dumps(plan.record(), sort_keys=True):
        return "was written under another chunk plan"  # (chunks of auvjax < 0.3 carry no plan: runs decide)
    if int(ds.attrs.get("chunk", -1)) != chunk.index or int(ds.attrs.get("group", -1)) != chunk.group:
        return "is labelled as another chunk"
    if "run" not in ds.coords or not np.array_equal(ds["run"].values, chunk.runs):
        return "holds other runs than this chunk"
    n = len(chunk.runs)
    m = int(sweep.scenario["n_followers"])
    for name in _expected_metrics(sweep, plan, chunk):
        if name not in ds.data_vars:
            return f"lacks the metric {name!r}"
    for name, var in ds.data_vars.items():
        if var.dims[:1] != ("run",) or var.shape[0] != n:
            return f"variable {name!r} has shape {var.shape}, not {n} runs"
        if "follower" in var.dims and var.sizes["follower"] != m:
            return f"variable {name!r} has {var.sizes['follower']} followers, not {m}"
    group = plan.groups[chunk.group]
    recs = [k for k in ds.data_vars if k.startswith("rec_")]
    if bool(group.save_every) != bool(recs):
        return "has records where none are saved" if recs else "lacks its records"
    if recs:
        from ..core import n_steps_for

        n_saved = n_steps_for(sweep.duration, sweep.dt) // group.save_every
        if ds.sizes.get("time") != n_saved:
            return f"has {ds.sizes.get('time')} record samples, not {n_saved}"
    return None


def check_chunk(out_dir: str | Path, chunk: Chunk, sweep: Sweep, plan: Plan) -> str | None:
    """``None`` when ``chunk`` of ``plan`` is stored and intact, else why it is not (module docstring)."""
    path = chunk_path(out_dir, chunk)
    if not path.is_file():
        return "missing"
    ds, problem = _try_read(path)
    return problem if ds is None else _chunk_problem(ds, sweep, plan, chunk)


def chunk_done(out_dir: str | Path, chunk: Chunk, sweep: Sweep, plan: Plan) -> bool:
    return check_chunk(out_dir, chunk, sweep, plan) is None


def chunk_identity(path: str | Path) -> tuple[str, dict[str, Any]] | None:
    """``(identity, plan record)`` that a chunk file declares, ``None`` if it does not open or say."""
    xr = _xr()
    try:
        with xr.open_dataset(io.BytesIO(Path(path).read_bytes()), engine=ENGINE) as ds:
            return str(ds.attrs["identity"]), json.loads(ds.attrs["plan"])
    except MemoryError:
        raise
    except Exception:  # noqa: BLE001 - a damaged file declares nothing
        return None


def _fill(n: int, template: Any) -> np.ndarray:
    shape = (n,) + template.shape[1:]
    if template.dtype == bool:
        return np.zeros(shape, bool)
    return np.full(shape, np.nan, template.dtype if template.dtype.kind == "f" else float)


def _assemble(parts: list[tuple[np.ndarray, dict[str, Any]]], rows_of: np.ndarray) -> dict[str, Any]:
    """Variables of all chunks placed at their runs' rows: run ``r`` at row ``searchsorted(rows_of, r)``
    (``rows_of`` the sorted run ids of the file; missing variables stay NaN)."""
    n = len(rows_of)
    out: dict[str, Any] = {}
    for runs, variables in parts:
        rows = np.searchsorted(rows_of, runs)
        for name, var in variables.items():
            if name not in out:
                out[name] = (var.dims, _fill(n, var.values))
            out[name][1][rows] = var.values
    return out


def _sweep_attrs(sweep: Sweep) -> dict[str, Any]:
    axes = [{"name": a.name, **a.attrs} for a in sweep.axes]
    return {
        "sweep_name": sweep.name,
        "description": sweep.description,
        "sweep_file": sweep.path or "",
        "sweep_sha256": sweep.sha256 or "",
        "identity": sweep.identity,
        "dims": json.dumps(list(sweep.dims)),
        "shape": json.dumps(list(sweep.shape)),
        "axes": json.dumps(axes, default=str),
        "controllers": json.dumps([c.label for c in sweep.controllers]),
        "n_steps": sweep.n_steps,
        "dt": sweep.dt,
        "duration": sweep.duration,
        "seed": sweep.seed,
        "common_disturbance": int(sweep.common_disturbance),
        "x64": int(sweep.x64),
        "integrator": sweep.integrator,
        "disturbance": int(sweep.disturbance),
        "scenario": json.dumps(sweep.scenario),
    }


def _coords(sweep: Sweep, runs: np.ndarray) -> dict[str, Any]:
    m = int(sweep.scenario["n_followers"])
    coords: dict[str, Any] = {"run": runs, "dof": DOF, "follower": [f"F{i + 1}" for i in range(m)]}
    coords.update({name: ("run", labels) for name, labels in axis_labels(sweep, runs).items()})
    return coords


def _saves(plan: Plan) -> bool:
    return any(g.save_every for g in plan.groups)


def merge(out_dir: str | Path, sweep: Sweep, plan: Plan) -> Path:
    """Merge every chunk file into ``results.nc`` (and ``records.nc``); atomic, idempotent.

    Every chunk is checked as :func:`check_chunk` does; a chunk that fails raises
    :class:`StoreError` and nothing is written. A sweep whose merged results cannot fit in
    memory is refused (:func:`auvjax.sweep.plan.check_results_size`): its chunks are its results.
    """
    from .plan import check_results_size

    xr = _xr()
    out_dir = Path(out_dir)
    check_results_size(sweep)  # the merge holds every run at once
    metric_parts, record_parts, time = [], [], None
    for chunk in plan.chunks:
        path = chunk_path(out_dir, chunk)
        ds, problem = _try_read(path)
        problem = problem or _chunk_problem(ds, sweep, plan, chunk)
        if problem:
            raise StoreError(f"{path} {problem}; run the same command again to recompute it")
        metric_parts.append((chunk.runs, {k: v for k, v in ds.data_vars.items() if not k.startswith("rec_")}))
        recs = {k[4:]: v for k, v in ds.data_vars.items() if k.startswith("rec_")}
        if recs:
            time = ds["time"].values
            record_parts.append((chunk.runs, recs))
    runs = np.arange(sweep.n_runs)
    m = int(sweep.scenario["n_followers"])
    data = _assemble(metric_parts, runs)
    coords = _coords(sweep, runs)
    if any("adjacency" in a.fields for a in sweep.axes):
        axis = next(a for a in sweep.axes if "adjacency" in a.fields)
        idx = np.unravel_index(runs, sweep.shape)[1 + sweep.axes.index(axis)]
        data["adjacency"] = (("run", "receiver", "sender"), np.asarray(axis.fields["adjacency"], np.float32)[idx])
        nodes = [f"F{i + 1}" for i in range(m)] + [f"L{i + 1}" for i in range(m, data["adjacency"][1].shape[-1])]
        coords.update(receiver=nodes, sender=nodes)
    ds = annotate(xr.Dataset(data, coords=coords, attrs=_sweep_attrs(sweep)), sweep)
    if record_parts:
        saved = np.sort(np.concatenate([r for r, _ in record_parts]))
        rec = _assemble(record_parts, saved)
        rec_coords = _coords(sweep, saved)
        rec_coords["time"] = time
        n_leaders = int(sweep.scenario["n_leaders"])
        rec_coords["leader"] = [f"L{int(sweep.scenario['n_followers']) + i + 1}" for i in range(n_leaders)]
        records = annotate(xr.Dataset(rec, coords=rec_coords, attrs=_sweep_attrs(sweep)), sweep, records=True)
        atomic_write(records, out_dir / RECORDS)
    path = out_dir / RESULTS
    atomic_write(ds, path)  # last: a results.nc with this identity means the merge finished
    return path


def _layout_problem(ds: Any, results: bool = True) -> str | None:
    """Why ``ds`` is not a merged file of the store (a chunk file, another netCDF file, a merge
    whose runs or attributes are not the sweep's), or ``None``; ``results``: ``results.nc``
    (every run, with its labels and ``diverged``), else ``records.nc`` (the saved runs)."""
    if "chunk" in ds.attrs:
        return "a chunk file, not the merged file of every chunk"
    try:
        dims, shape = json.loads(ds.attrs["dims"]), json.loads(ds.attrs["shape"])
        n = int(np.prod(shape))
        ok = isinstance(dims, list) and isinstance(shape, list) and len(dims) == len(shape)
    except (KeyError, TypeError, ValueError):
        return "not a sweep's merged file (no sweep attributes dims and shape)"
    if not ok:
        return "not a sweep's merged file (its dims and shape disagree)"
    if not results:  # records.nc: the saved runs only
        return None
    if "run" not in ds.coords or ds.sizes.get("run") != n or not np.array_equal(ds["run"].values, np.arange(n)):
        return f"not the merged file of every run (it holds {ds.sizes.get('run', 0)} of the {n} runs)"
    missing = [d for d in dims if d not in ds.coords] + ([] if "diverged" in ds else ["diverged"])
    if missing:
        return f"not a sweep's merged file (no {', '.join(missing)})"
    return None


def _merged_problem(path: Path, sweep: Sweep, n_runs: int | None) -> str | None:
    if not path.is_file():
        return f"{path.name} is missing"
    xr = _xr()
    try:
        with xr.open_dataset(path, engine=ENGINE) as ds:
            if ds.attrs.get("identity") != sweep.identity:
                return f"{path.name} belongs to another sweep"
            layout = _layout_problem(ds, results=n_runs is not None)
            if layout is not None:
                return f"{path.name} is {layout}"
            if n_runs is not None and ds.sizes.get("run") != n_runs:
                return f"{path.name} holds {ds.sizes.get('run')} runs, not {n_runs}"
            for var in ds.data_vars.values():
                var.values  # noqa: B018 - reads the data to the end (a truncated file fails here)
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged file
        return f"{path.name} is unreadable ({type(exc).__name__})"
    return None


def check_results(out_dir: str | Path, sweep: Sweep, plan: Plan) -> str | None:
    """``None`` when ``results.nc`` (and ``records.nc`` where runs save records) are this sweep's, intact."""
    out_dir = Path(out_dir)
    problem = _merged_problem(out_dir / RESULTS, sweep, sweep.n_runs)
    if problem is None and _saves(plan):
        problem = _merged_problem(out_dir / RECORDS, sweep, None)
    return problem


def _open_store_file(path: Path, out_dir: str | Path, results: bool = True) -> Any:
    ds, problem = _try_read(path)
    if ds is not None:
        problem = _layout_problem(ds, results)
        ds = ds if problem is None else None
    if ds is None:
        raise StoreError(
            f"{path} is {problem}: run `auvjax sweep FILE.toml --out {out_dir}` again with the sweep file to rebuild it"
        )
    return ds


def open_results(out_dir: str | Path) -> Any:
    """The merged results of a finished sweep as an in-memory ``xarray.Dataset`` (flat ``run``)."""
    path = Path(out_dir) / RESULTS
    if not path.is_file():
        raise FileNotFoundError(
            f"no {RESULTS} in {out_dir}: run `auvjax sweep FILE.toml --out {out_dir}` first (it resumes an unfinished one)"
        )
    return _open_store_file(path, out_dir)


def open_records(out_dir: str | Path) -> Any:
    """Saved samples (``rec`` variables over run x time x ...) or ``None`` when nothing was saved."""
    path = Path(out_dir) / RECORDS
    return _open_store_file(path, out_dir, results=False) if path.is_file() else None


def to_grid(ds: Any) -> Any:
    """Reshape a complete flat dataset to dims ``(controller, *axes, ...)`` with label coordinates."""
    xr = _xr()
    dims = json.loads(ds.attrs["dims"])
    shape = tuple(json.loads(ds.attrs["shape"]))
    n = int(np.prod(shape))
    if ds.sizes["run"] != n or not np.array_equal(ds["run"].values, np.arange(n)):
        raise ValueError("to_grid needs the complete, ordered dataset of open_results")
    strides = [int(np.prod(shape[i + 1 :])) for i in range(len(shape))]
    coords: dict[str, Any] = {d: ds[d].values[np.arange(s) * st] for d, s, st in zip(dims, shape, strides)}
    coords.update({k: v for k, v in ds.coords.items() if "run" not in v.dims})
    data = {}
    for name, var in ds.data_vars.items():
        if var.dims[0] != "run":
            data[name] = var
            continue
        data[name] = (tuple(dims) + var.dims[1:], var.values.reshape(shape + var.shape[1:]))
    return xr.Dataset(data, coords=coords, attrs=ds.attrs)
