"""The manifest of a sweep folder and the checks that make re-running it safe.

Contract::

    check_dir(out_dir, sweep, force) -> dict | None   # the manifest to resume, or None (fresh)
    clear_dir(out_dir)                                # remove only what a sweep writes
    new_manifest(sweep, plan) -> dict
    write_manifest(out_dir, manifest); read_manifest(out_dir) -> dict | None
    write_session(out_dir, session); read_sessions(out_dir) -> list[dict]

``manifest.json`` holds the sweep file's text and sha256, the sweep's identity hash (what
the runs depend on: parsed file less name/description, plus the base scenario), the chunk
plan, the package/JAX versions and the device, the seed, and when finished the sessions
that ran it with their wall, compile and run times. A folder whose manifest has another
identity is refused unless ``force``. Each process of each invocation writes its own
session file (``sessions/``), so concurrent processes never write the same file. The folder
rules (lock, identity, damage, ``--force``, durable writes) are :mod:`auvjax.runfolder`'s;
this module adds what is a sweep's own: the chunk files' declarations, the manifest rebuilt
from them, and the chunk plan.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from .. import _io
from ..runfolder import LOCK, FolderKind
from .plan import Plan, plan_from_record
from .spec import Sweep
from .store import CHUNKS, RECORDS, RESULTS, StoreError, chunk_identity
from .toml import SweepError

MANIFEST = "manifest.json"
SESSIONS = "sessions"
FORMAT = "auvjax-sweep/1"
#: Everything a sweep writes into its folder (all that ``--force`` removes but the held lock).
OWNED = (MANIFEST, RESULTS, RECORDS, CHUNKS, SESSIONS, "report", LOCK)
#: The folder rules of a sweep (:mod:`auvjax.runfolder`).
FOLDER = FolderKind("sweep", MANIFEST, FORMAT, OWNED, error=SweepError, store_error=StoreError, required=("plan",))


def load_manifest(out_dir: str | Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(manifest, None)``, ``(None, None)`` when there is none, ``(None, why)`` when it is damaged."""
    return FOLDER.load(out_dir)


def read_manifest(out_dir: str | Path) -> dict[str, Any] | None:
    """The manifest, ``None`` when there is none; a damaged one raises :class:`SweepError`."""
    return FOLDER.read(out_dir)


def write_manifest(out_dir: str | Path, manifest: dict[str, Any]) -> None:
    FOLDER.write(out_dir, manifest)


def folder_lock(out_dir: str | Path, *, readonly_ok: bool = False, lead: bool | None = None):
    """The sweep folder's lock (:func:`auvjax.runfolder.folder_lock`): a second sweep is refused."""
    return FOLDER.lock(out_dir, readonly_ok=readonly_ok, lead=lead)


def clear_dir(out_dir: str | Path) -> None:
    """Remove the files a sweep writes (``OWNED``), nothing else (the lock stays: it is held)."""
    FOLDER.clear(out_dir)


def _declared(out: Path) -> dict[str, dict[str, Any]]:
    """identity -> plan record over the chunk files that open and say whose they are."""
    found: dict[str, dict[str, Any]] = {}
    folder = out / CHUNKS
    for path in sorted(folder.glob("*.nc")) if folder.is_dir() else []:
        declared = chunk_identity(path)
        if declared is not None:
            found.setdefault(declared[0], declared[1])
    return found


def check_dir(
    out_dir: str | Path, sweep: Sweep, force: bool, say: Callable[[str], None] | None = None
) -> dict[str, Any] | None:
    """The manifest to resume from, ``None`` for a fresh start; refuse another sweep's folder.

    Without a usable manifest (deleted, half-written, edited), the folder is resumed from its
    chunk files when they are this sweep's (the returned manifest then has ``rebuilt`` set),
    and refused when any chunk file or ``results.nc`` declares another sweep.
    """
    say = say or (lambda _msg: None)
    out = Path(out_dir)
    FOLDER.check_path(out)
    if force:
        return None
    manifest, problem = load_manifest(out)
    old = (manifest or {}).get("sweep", {})
    what = f"results of a different sweep ({old.get('name')!r} from {old.get('path')}, sha256 {str(old.get('sha256'))[:12]})"
    FOLDER.refuse_other(out, manifest, sweep.identity, what)
    if manifest is not None:
        try:
            plan_from_record(sweep, manifest["plan"])
            return manifest
        except (ValueError, KeyError, TypeError):
            manifest, problem = None, f"{out / MANIFEST} records a chunk plan that does not fit this sweep (edited?)"
    if not out.is_dir():
        return None
    if problem is None:
        FOLDER.refuse_foreign(out)
    declared = _declared(out)
    others = [i for i in declared if i != sweep.identity]
    results_id = _results_identity(out)
    if results_id is not None and results_id != sweep.identity:
        others.append(results_id)
    what = problem or f"{out} has no {MANIFEST}"
    if others:
        raise SweepError(
            f"{what}, and it holds results of another sweep (identity {others[0][:12]}); "
            "give another --out, or --force to replace them"
        )
    if sweep.identity in declared:
        try:
            plan_from_record(sweep, declared[sweep.identity])
        except (ValueError, KeyError, TypeError):
            say(f"{what}; its chunk files record a plan that does not fit: starting a new plan")
            return None
        say(f"{what}: resuming from this sweep's chunk files")
        return {"identity": sweep.identity, "plan": declared[sweep.identity], "status": "running", "rebuilt": True}
    if problem:
        say(f"{problem}: starting afresh (no chunk file of this sweep to resume from)")
    return None


def _results_identity(out: Path) -> str | None:
    path = out / RESULTS
    if not path.is_file():
        return None
    try:
        import xarray

        with xarray.open_dataset(path, engine="h5netcdf") as ds:
            return str(ds.attrs.get("identity"))
    except MemoryError:
        raise
    except Exception:  # noqa: BLE001 - a damaged results.nc declares nothing; it is rebuilt
        return None


def environment() -> dict[str, Any]:
    """Package versions and the device, for the manifest."""
    import jax

    versions = {"python": sys.version.split()[0]}
    for pkg in ("auvjax", "jax", "jaxlib", "numpy", "xarray", "h5netcdf"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    local = jax.local_devices()
    device = {
        "platform": local[0].platform,
        "kind": local[0].device_kind,
        "local_devices": len(local),
        "global_devices": jax.device_count(),
        "processes": jax.process_count(),
        "host": platform.node(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
    }
    return {"versions": versions, "device": device}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def new_manifest(sweep: Sweep, plan: Plan) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "status": "running",
        "identity": sweep.identity,
        "sweep": {"name": sweep.name, "path": sweep.path, "sha256": sweep.sha256, "text": sweep.text},
        "seed": sweep.seed,
        "n_runs": sweep.n_runs,
        "n_steps": sweep.n_steps,
        "dims": list(sweep.dims),
        "shape": list(sweep.shape),
        "plan": plan.record(),
        **environment(),
    }


def write_session(out_dir: str | Path, session: dict[str, Any]) -> None:
    folder = Path(out_dir) / SESSIONS
    folder.mkdir(parents=True, exist_ok=True)
    _io.write_json_atomic(
        folder / f"{session['started'].replace(':', '')}-p{session['process']}.json", session, default=str
    )


def read_sessions(out_dir: str | Path) -> list[dict[str, Any]]:
    folder = Path(out_dir) / SESSIONS
    if not folder.is_dir():
        return []
    sessions = []
    for path in sorted(folder.glob("*.json")):
        try:
            session = json.loads(path.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue  # a session file cut short by a kill or a full disk: its account is lost, not the runs
        if isinstance(session, dict) and "status" in session and "process" in session:
            sessions.append(session)
    return sessions
